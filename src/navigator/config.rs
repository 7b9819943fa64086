//! One configuration for the whole loop: the robot's shape, the costmap,
//! the planner, progress checking and refinement. The simulator's scenario
//! files and the ROS 2 node's TOML both embed it, so both run with the same
//! defaults; the inflation and planner radii are derived from
//! [`RobotShape`] and cannot disagree.

use serde::{Deserialize, Serialize};

use super::NavigatorError;
use crate::costmap::{CostmapGeometry, InflationConfig, PlantLayerConfig};
use crate::planner::PlannerConfig;
use crate::progress::ProgressConfig;
use crate::refine::RefineConfig;
use crate::voxel_map::{VoxelMapConfig, VoxelMapError};

/// The robot's footprint: a box centred on the base frame, x forward.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotShape {
    /// `[length, width]`, metres.
    pub footprint: [f64; 2],
}

impl Default for RobotShape {
    fn default() -> Self {
        Self { footprint: [0.5, 0.4] }
    }
}

impl RobotShape {
    /// Radius of the smallest circle around the footprint. The planner
    /// treats the robot as a point on the inflated costmap, so this is the
    /// radius it keeps from lethal cells: with the true inscribed radius
    /// the corners clip pots when it turns.
    pub fn circumscribed_radius(&self) -> f64 {
        self.footprint[0].hypot(self.footprint[1]) / 2.0
    }
}

/// The costmap's extent and layers (nav2 names where nav2 has them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostmapConfig {
    /// Lower-left corner `[x, y]` in the map frame, metres.
    pub origin: [f64; 2],
    /// Extent `[x, y]`, metres.
    pub size: [f64; 2],
    /// Cell size, metres; also the voxel size.
    pub resolution: f64,
    /// The plant-aware layer.
    pub plant_layer: PlantLayerConfig,
    /// Inflation reaches this far from lethal cells, metres.
    pub inflation_radius: f64,
    /// Inflation decay beyond the robot's radius, 1/m (nav2's `cost_scaling_factor`).
    pub cost_scaling_factor: f64,
    /// `[near, far]`, metres: pixels without a depth return clear their ray
    /// between these distances (see `VoxelMapConfig::no_return_clearing`),
    /// so a person who walked away leaves no phantom; `[0, 0]` disables it.
    pub no_return_clearing: [f64; 2],
}

impl Default for CostmapConfig {
    fn default() -> Self {
        let i = InflationConfig::default();
        Self {
            origin: [-10.0, -10.0],
            size: [20.0, 20.0],
            resolution: 0.05,
            plant_layer: PlantLayerConfig::default(),
            inflation_radius: i.inflation_radius,
            cost_scaling_factor: i.cost_scaling_factor,
            no_return_clearing: [0.8, 4.0],
        }
    }
}

/// Planner settings; the radius it keeps comes from [`RobotShape`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanningConfig {
    /// Whether unknown cells may be planned through.
    pub allow_unknown: bool,
    /// Cost used for unknown cells when they are allowed (0..=252).
    pub unknown_cost: u8,
    /// Weight of cell cost against distance.
    pub cost_weight: f64,
    /// How long the robot holds still for cells that moved into its path
    /// (seen as bare floor, then lethal) before it takes a detour round
    /// them or reports being stuck, seconds; 0 never waits. See
    /// [`NavEvent::Waiting`](super::NavEvent::Waiting).
    pub wait_for_movers_s: f64,
}

impl Default for PlanningConfig {
    fn default() -> Self {
        let p = PlannerConfig::default();
        Self {
            allow_unknown: p.allow_unknown,
            unknown_cost: p.unknown_cost,
            cost_weight: p.cost_weight,
            wait_for_movers_s: 5.0,
        }
    }
}

/// Everything the [`Navigator`](super::Navigator) needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NavigatorConfig {
    /// The robot's shape: inflation and planning radii come from it.
    pub robot: RobotShape,
    /// The costmap.
    pub costmap: CostmapConfig,
    /// The planner.
    pub planner: PlanningConfig,
    /// Stuck detection while driving.
    pub progress: ProgressConfig,
    /// Touch, imprinting, guard and replay.
    pub refine: RefineConfig,
    /// A hand keypoint is matched to the cached frame nearest its stamp
    /// within this, seconds.
    pub hand_tolerance_s: f64,
}

impl Default for NavigatorConfig {
    fn default() -> Self {
        Self {
            robot: RobotShape::default(),
            costmap: CostmapConfig::default(),
            planner: PlanningConfig::default(),
            progress: ProgressConfig::default(),
            refine: RefineConfig::default(),
            hand_tolerance_s: 0.05,
        }
    }
}

/// Largest costmap side, cells: a 20 km × 20 km map at 5 cm would not fit
/// in memory, and a typo should be named rather than attempted.
const MAX_CELLS_PER_SIDE: f64 = 20_000.0;
/// Cell sizes that make sense for a ground robot among plants, metres:
/// finer than 1 cm costs memory for nothing a depth camera resolves,
/// coarser than 1 m hides every stem.
const RESOLUTION_RANGE: std::ops::RangeInclusive<f64> = 0.01..=1.0;
/// Largest footprint side and inflation radius, metres.
const MAX_ROBOT_M: f64 = 10.0;
/// Longest hold for something that moved into the path, seconds: longer
/// is a robot that has stopped working, not one that waits.
const MAX_WAIT_S: f64 = 60.0;

fn invalid(field: &str, message: impl std::fmt::Display) -> NavigatorError {
    NavigatorError::Config { field: field.into(), message: message.to_string() }
}

impl NavigatorConfig {
    /// Checks every value; the error names the field.
    pub fn validate(&self) -> Result<(), NavigatorError> {
        let r = self.robot.footprint;
        if !r.iter().all(|v| v.is_finite() && *v > 0.0 && *v <= MAX_ROBOT_M) {
            return Err(invalid("robot.footprint", format!("{r:?} must be two lengths in (0, {MAX_ROBOT_M}] m")));
        }
        self.geometry()?;
        let c = &self.costmap;
        c.plant_layer.validate().map_err(|m| invalid("costmap.plant_layer", m))?;
        // `inflation()` widens a short radius to the robot's; a NaN or a
        // negative one is a mistake to name, not to widen.
        let ri = c.inflation_radius;
        if !(ri.is_finite() && (0.0..=MAX_ROBOT_M).contains(&ri)) {
            return Err(invalid("costmap.inflation_radius", format!("{ri} must be in [0, {MAX_ROBOT_M}] m")));
        }
        self.inflation().validate().map_err(|m| invalid("costmap.inflation_radius", m))?;
        self.planner_config().validate().map_err(|e| invalid("planner", e))?;
        let w = self.planner.wait_for_movers_s;
        if !(w.is_finite() && (0.0..=MAX_WAIT_S).contains(&w)) {
            return Err(invalid("planner.wait_for_movers_s", format!("{w} must be in [0, {MAX_WAIT_S}] s")));
        }
        self.progress.validate().map_err(|e| invalid("progress", e))?;
        self.refine.validate().map_err(|e| invalid("refine", e))?;
        VoxelMapConfig::validate(&self.voxel_map()).map_err(|e| {
            let field = match e {
                VoxelMapError::BadNoReturnClearing { .. } => "costmap.no_return_clearing",
                _ => "costmap.resolution",
            };
            invalid(field, e)
        })?;
        let t = self.hand_tolerance_s;
        if !(t.is_finite() && t >= 0.0) {
            return Err(invalid("hand_tolerance_s", format!("{t} must be finite and >= 0")));
        }
        Ok(())
    }

    /// The costmap's cells.
    pub fn geometry(&self) -> Result<CostmapGeometry, NavigatorError> {
        let c = &self.costmap;
        if !(c.resolution.is_finite() && RESOLUTION_RANGE.contains(&c.resolution)) {
            return Err(invalid(
                "costmap.resolution",
                format!("{} must be in [{}, {}] m", c.resolution, RESOLUTION_RANGE.start(), RESOLUTION_RANGE.end()),
            ));
        }
        if !c.origin.iter().all(|v| v.is_finite()) {
            return Err(invalid("costmap.origin", format!("{:?} must be finite", c.origin)));
        }
        let mut cells = [0u32; 2];
        for (n, (side, name)) in cells.iter_mut().zip(c.size.iter().zip(["size[0]", "size[1]"])) {
            let count = (side / c.resolution).round();
            if !(side.is_finite() && *side > 0.0 && (1.0..=MAX_CELLS_PER_SIDE).contains(&count)) {
                return Err(invalid(
                    &format!("costmap.{name}"),
                    format!("{side} m at {} m a cell must give 1 to {MAX_CELLS_PER_SIDE} cells", c.resolution),
                ));
            }
            *n = count as u32;
        }
        CostmapGeometry::new(c.origin[0], c.origin[1], c.resolution, cells[0], cells[1])
            .map_err(|e| invalid("costmap", e))
    }

    /// Inflation for the robot's shape.
    pub fn inflation(&self) -> InflationConfig {
        let c = &self.costmap;
        InflationConfig::for_robot(
            self.robot.circumscribed_radius(),
            c.inflation_radius,
            c.cost_scaling_factor,
            c.resolution,
        )
    }

    /// The planner's settings with the radius the inflation uses.
    pub fn planner_config(&self) -> PlannerConfig {
        let p = &self.planner;
        PlannerConfig {
            allow_unknown: p.allow_unknown,
            unknown_cost: p.unknown_cost,
            cost_weight: p.cost_weight,
            inscribed_radius: self.inflation().inscribed_radius,
        }
    }

    /// The voxel map: voxels as large as costmap cells.
    pub fn voxel_map(&self) -> VoxelMapConfig {
        VoxelMapConfig {
            voxel_size: self.costmap.resolution,
            no_return_clearing: self.costmap.no_return_clearing,
            ..Default::default()
        }
    }
}
