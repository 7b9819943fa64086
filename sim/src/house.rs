//! A whole greenhouse for benchmarks: a generated 100 m × 40 m house of
//! 20 rows with heating pipes and objects, and a drive along every aisle.

use nalgebra::{Isometry3, Point2, Point3};
use plantnav::camera::optical_pose;
use plantnav::navigator::NavigatorConfig;

use crate::{ObjectSpec, RowSpec, WorldSpec};

/// House length (along x, the rows' direction), metres.
pub const LENGTH: f64 = 100.0;
/// House width (along y), metres.
pub const WIDTH: f64 = 40.0;
/// Rows, 2 m apart across the house's width.
pub const ROWS: usize = 20;

/// The house: 20 rows 2 m apart, a heating pipe along each row at the
/// aisle's edge, and a box, a pot or a shelf every 9 m, 0.35 m off an
/// aisle's centre line.
pub fn house() -> WorldSpec {
    let mut rows = Vec::new();
    let mut objects = Vec::new();
    for r in 0..ROWS {
        let y = 1.0 + 2.0 * r as f64;
        rows.push(RowSpec {
            from: [2.0, y],
            to: [LENGTH - 2.0, y],
            spacing: 0.45,
            height: 1.1,
            leaf_reach: 0.35,
            variety: Default::default(),
            end_overgrowth: 0.0,
            end_variety: None,
        });
        objects.push(ObjectSpec::Pipe { from: [2.0, y + 0.55, 0.1], to: [LENGTH - 2.0, y + 0.55, 0.1], radius: 0.03 });
    }
    for (n, x) in (0..).zip((6..LENGTH as usize - 4).step_by(9)) {
        let (x, y) = (x as f64, 2.0 + 2.0 * (n % (ROWS - 1)) as f64 - 0.35);
        objects.push(match n % 3 {
            0 => ObjectSpec::Box { at: [x, y], size: [0.4, 0.3, 0.5], yaw_deg: 0.0 },
            1 => ObjectSpec::Pot { at: [x, y] },
            _ => ObjectSpec::Shelf { at: [x, y], size: [0.8, 0.3, 1.2], yaw_deg: 0.0 },
        });
    }
    WorldSpec { seed: 7, ground: Default::default(), rows, objects }
}

/// The drive: along each of the 19 aisles between the rows, alternating
/// direction, `step` apart: `(x, y, yaw, end of the aisle)`.
pub fn drive(step: f64) -> Vec<(f64, f64, f64, Point2<f64>)> {
    let mut poses = Vec::new();
    for a in 0..ROWS - 1 {
        let y = 2.0 * (a + 1) as f64;
        let (x0, x1, yaw) =
            if a % 2 == 0 { (1.0, LENGTH - 1.0, 0.0) } else { (LENGTH - 1.0, 1.0, std::f64::consts::PI) };
        let n = ((x1 - x0).abs() / step) as usize;
        for i in 0..=n {
            let x = x0 + (x1 - x0).signum() * step * i as f64;
            poses.push((x, y, yaw, Point2::new(x1, y)));
        }
    }
    poses
}

/// A navigator whose costmap covers the house (1 m margin) at the
/// default 0.05 m.
pub fn navigator_config() -> NavigatorConfig {
    let mut config = NavigatorConfig::default();
    config.costmap.origin = [-1.0, -1.0];
    config.costmap.size = [LENGTH + 2.0, WIDTH + 2.0];
    config
}

/// The camera of a robot at `(x, y)` heading `yaw`: 0.6 m up, 20° down.
pub fn camera_pose(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
    optical_pose(Point3::new(x, y, 0.6), yaw, 20f64.to_radians())
}
