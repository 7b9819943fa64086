//! Randomised scenarios for campaigns: greenhouse bays nobody wrote,
//! deterministic by seed, each an ordinary scenario file, with
//! expectations from the world's true geometry rather than from an author.
//!
//! A bay has 2–4 rows with a cross aisle (0.9–2.5 m) at their east end;
//! the robot drives through that aisle from one side of the bay to the
//! other. Row ends reach into the aisle with overgrowth of any variety and
//! depth (often the flowering variety the shipped model misreads), and
//! boxes, pots, shelves and bystanders stand at random places, some inside
//! the foliage. Walls close the bay, so the cross aisle is the only way;
//! they are built structure, on the robot's surveyed map like the row pots
//! and pipes ([`ObjectSpec::Wall`]), while boxes are not. A
//! person touches what the robot names, and sometimes first the air or an
//! object. The whole layout is then turned by 0, 90, 180 or 270 degrees.
//!
//! Expectations: `goal_reached = true` where a robot that may push through
//! leaves only (never stems, pots, objects or people) fits from start to
//! goal on the true geometry ([`goal_reachable`]), and not judged where it
//! does not; at most 3 touches per
//! overgrown row end; no
//! object or bystander may be named for touching. The runner's judge
//! fails any run in which a real obstacle cell is freed or planned
//! through.

use std::path::{Path, PathBuf};

use nalgebra::{Point2, Rotation2, Vector2};
use plantnav::costmap::CostmapGeometry;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::person::PersonSpec;
use crate::render::Lighting;
use crate::scenario::{Expectations, ModelSpec, NetworkSpec, RobotTask, Scenario, ScenarioSpec};
use crate::world::{GroundKind, ObjectSpec, RowSpec, World, WorldSpec};
use crate::{SimError, Variety};

/// Touches a generated scenario allows per overgrown row end (a blockage).
pub const MAX_TOUCHES: usize = 3;

/// Extra clearance beyond the robot's circumscribed radius that the
/// ground-truth check asks for, metres: a way the planner can only just
/// squeeze through is not one the expectation should demand.
const CLEARANCE_MARGIN_M: f64 = 0.05;

/// The name of scenario `index` of a campaign with `seed`.
pub fn name(seed: u64, index: u64) -> String {
    format!("campaign_{seed}_{index:05}")
}

/// Scenario `index` of the campaign with `seed` (the same pair always gives
/// the same scenario). Its `path` is `<dir>/<name>.toml` once [`write`]n;
/// until then it is just the name.
pub fn generate(seed: u64, index: u64) -> Result<Scenario, SimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let n_rows = rng.random_range(2..=4u32);
    let aisle: f64 = rng.random_range(0.9..2.5);
    let spacing = rng.random_range(1.3..2.0);
    let length = rng.random_range(4.0..7.0);
    let x_end = length - 0.5;
    let reach = rng.random_range(0.3..0.5);
    let half_bay = f64::from(n_rows - 1) / 2.0 * spacing;
    let variety = |rng: &mut ChaCha8Rng| {
        if rng.random::<f64>() < 0.55 {
            Variety::Flowering
        } else {
            [Variety::Common, Variety::Yellowing, Variety::Shadow][rng.random_range(0..3)]
        }
    };
    let rows: Vec<RowSpec> = (0..n_rows)
        .map(|r| {
            let y = f64::from(r) * spacing - half_bay;
            let overgrown = rng.random::<f64>() < 0.6;
            RowSpec {
                from: [-0.5, y],
                to: [x_end, y],
                spacing: rng.random_range(0.45..0.6),
                height: rng.random_range(0.9..1.3),
                leaf_reach: reach,
                variety: Variety::Common,
                end_overgrowth: if overgrown { rng.random_range(0.4..aisle.max(0.5)) } else { 0.0 },
                end_variety: overgrown.then(|| variety(&mut rng)),
            }
        })
        .collect();
    // The cross aisle runs north–south between the row ends and the east wall.
    let (aisle_x0, aisle_x1) = (x_end, x_end + aisle);
    let y_wall = half_bay + 2.0;
    let mut objects = vec![
        ObjectSpec::Wall { at: [-1.05, 0.0], size: [0.3, 2.0 * y_wall, 1.0], yaw_deg: 0.0 },
        ObjectSpec::Wall { at: [aisle_x1 + 0.15, 0.0], size: [0.3, 2.0 * y_wall, 1.0], yaw_deg: 0.0 },
        ObjectSpec::Pipe { from: [-1.2, -y_wall, 0.15], to: [aisle_x1 + 0.3, -y_wall, 0.15], radius: 0.035 },
        ObjectSpec::Pipe { from: [-1.2, y_wall, 0.15], to: [aisle_x1 + 0.3, y_wall, 0.15], radius: 0.035 },
    ];
    let mut things = Vec::new();
    for _ in 0..rng.random_range(0..=2) {
        let at = [rng.random_range(aisle_x0 + 0.15..aisle_x1 - 0.15), rng.random_range(-half_bay..=half_bay)];
        things.push(at);
        objects.push(match rng.random_range(0..4) {
            0 => ObjectSpec::Box {
                at,
                size: [rng.random_range(0.25..0.6), rng.random_range(0.25..0.6), rng.random_range(0.2..0.8)],
                yaw_deg: rng.random_range(0.0..90.0),
            },
            1 => ObjectSpec::Pot { at },
            2 => ObjectSpec::Shelf { at, size: [0.6, 0.4, 1.0], yaw_deg: rng.random_range(0.0..90.0) },
            _ => ObjectSpec::Person { at },
        });
    }
    let x_robot = (aisle_x0 + aisle_x1) / 2.0;
    // 1.4 m from the outer rows' lines: the robot sees the row ends from
    // where it starts, not only the leaves against its camera.
    let start = [x_robot, -(half_bay + 1.4), 90.0];
    let goal = [x_robot, half_bay + 1.4];
    // The person waits south of the bay, west of the robot's way.
    let person_start = [x_end - 1.0, -(half_bay + 1.2)];
    let mut touch = Vec::new();
    if rng.random::<f64>() < 0.2 {
        // A first touch on the wrong thing: the air, or an object.
        touch.push(match things.first() {
            Some(at) if rng.random::<bool>() => [at[0], at[1], 0.3],
            _ => [x_robot, -half_bay + 0.2, 1.4],
        });
    }
    let blockages = rows.iter().filter(|r| r.end_overgrowth > 0.0).count().max(1);
    let turn = f64::from(rng.random_range(0..4u8)) * 90.0;
    let rot = Rotation2::new(turn.to_radians());
    let r = |p: [f64; 2]| -> [f64; 2] { (rot * Point2::from(p)).into() };
    let world = WorldSpec {
        seed: rng.random(),
        ground: if rng.random::<bool>() { GroundKind::Concrete } else { GroundKind::Soil },
        rows: rows.into_iter().map(|row| RowSpec { from: r(row.from), to: r(row.to), ..row }).collect(),
        objects: objects.into_iter().map(|o| rotate_object(o, &rot)).collect(),
    };
    let corners = [[-1.2, -y_wall - 0.1], [aisle_x1 + 0.3, y_wall + 0.1]];
    let (lo, hi) = corners.iter().map(|&c| r(c)).fold(([f64::MAX; 2], [f64::MIN; 2]), |(lo, hi), p| {
        ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
    });
    let name = name(seed, index);
    let lighting = Lighting {
        sun_direction: [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.3..1.0)],
        sun: rng.random_range(0.5..0.9),
        ambient: rng.random_range(0.25..0.45),
        ..Lighting::default()
    };
    let start_xy = r([start[0], start[1]]);
    let mut spec = ScenarioSpec {
        name: name.clone(),
        description: format!(
            "Generated by plantnav_sim::campaign (seed {seed}, index {index}): {n_rows} rows, a {aisle:.2} m cross aisle, \
             {} objects in it, turned {turn:.0} degrees.",
            things.len()
        ),
        world: PathBuf::from(format!("{name}_world.toml")),
        seed: rng.random_range(0..1_000_000),
        time_limit: 60.0,
        dt: 0.2,
        robot: RobotTask {
            start: [start_xy[0], start_xy[1], start[2] + turn],
            goal: r(goal),
            goal_tolerance: 0.3,
            body: Default::default(),
        },
        camera: Default::default(),
        noise: Default::default(),
        lighting,
        model: ModelSpec::Network(NetworkSpec::default()),
        person: Some(PersonSpec {
            start: r(person_start),
            walk: Vec::new(),
            touch: touch
                .into_iter()
                .map(|t| {
                    let [x, y] = r([t[0], t[1]]);
                    [x, y, t[2]]
                })
                .collect(),
            speed: 0.8,
            dwell: 1.5,
            wait_for_stuck: true,
            touch_named: MAX_TOUCHES * blockages,
            keypoint_noise_px: 2.0,
        }),
        costmap: Default::default(),
        planner: Default::default(),
        progress: Default::default(),
        known_structure: true,
        expect: Expectations {
            max_touches: Some(MAX_TOUCHES * blockages),
            never_named: things.iter().map(|&t| r(t)).collect(),
            ..Default::default()
        },
    };
    spec.costmap.origin = lo;
    spec.costmap.size = [hi[0] - lo[0], hi[1] - lo[1]];
    let mut scenario = Scenario { spec, world, path: PathBuf::from(format!("{name}.toml")) };
    let built = scenario.world.build()?;
    // Where the truth finds no way, the goal is not judged: a gap under
    // the margin may still let the robot through without meeting anything,
    // and what it must not enter is the judge's to check on every run.
    scenario.spec.expect.goal_reached = goal_reachable(&scenario, &built)?.then_some(true);
    scenario.validate()?;
    Ok(scenario)
}

fn rotate_object(o: ObjectSpec, rot: &Rotation2<f64>) -> ObjectSpec {
    let r = |p: [f64; 2]| -> [f64; 2] { (rot * Point2::from(p)).into() };
    let deg = rot.angle().to_degrees();
    match o {
        ObjectSpec::Box { at, size, yaw_deg } => ObjectSpec::Box { at: r(at), size, yaw_deg: yaw_deg + deg },
        ObjectSpec::Wall { at, size, yaw_deg } => ObjectSpec::Wall { at: r(at), size, yaw_deg: yaw_deg + deg },
        ObjectSpec::Shelf { at, size, yaw_deg } => ObjectSpec::Shelf { at: r(at), size, yaw_deg: yaw_deg + deg },
        ObjectSpec::Pipe { from, to, radius } => {
            let (f, t) = (r([from[0], from[1]]), r([to[0], to[1]]));
            ObjectSpec::Pipe { from: [f[0], f[1], from[2]], to: [t[0], t[1], to[2]], radius }
        }
        ObjectSpec::Pot { at } => ObjectSpec::Pot { at: r(at) },
        ObjectSpec::Person { at } => ObjectSpec::Person { at: r(at) },
    }
}

/// Whether a robot that may push through leaves only fits from the
/// scenario's start to its goal on the true geometry: every cell within
/// the robot's circumscribed radius (plus a small margin) of a real
/// obstacle in its height band is closed, and the rest is searched.
///
/// The band is the costmap's, `[ground_clearance, robot_height]`: the
/// height the robot is configured to keep clear and the one the runner's
/// judge holds it to (a plan into an obstacle there fails the run). The
/// body's own height would count a way under a bystander's torso or a
/// shelf board as open that no plan may take.
pub fn goal_reachable(scenario: &Scenario, world: &World) -> Result<bool, SimError> {
    let s = &scenario.spec;
    let c = &s.costmap;
    let g = CostmapGeometry::new(
        c.origin[0],
        c.origin[1],
        c.resolution,
        (c.size[0] / c.resolution).ceil() as u32,
        (c.size[1] / c.resolution).ceil() as u32,
    )
    .map_err(|e| SimError::Invalid { field: "costmap".into(), message: e.to_string() })?;
    let band = (c.plant_layer.ground_clearance, c.plant_layer.robot_height);
    let blocked = world.obstacle_cells(&g, band, g.resolution / 2.0);
    let [l, w] = s.robot.body.footprint;
    let radius = l.hypot(w) / 2.0 + CLEARANCE_MARGIN_M;
    let k = (radius / g.resolution).ceil() as i64;
    let (width, height) = (i64::from(g.width), i64::from(g.height));
    let mut closed = vec![false; g.len()];
    for (index, _) in blocked.iter().enumerate().filter(|(_, b)| **b) {
        let (i, j) = (index as i64 % width, index as i64 / width);
        for dj in -k..=k {
            for di in -k..=k {
                let (ii, jj) = (i + di, j + dj);
                let d = Vector2::new(di as f64, dj as f64) * g.resolution;
                if ii >= 0 && jj >= 0 && ii < width && jj < height && d.norm() <= radius {
                    closed[(jj * width + ii) as usize] = true;
                }
            }
        }
    }
    let cell = |p: [f64; 2]| g.world_to_cell(p[0], p[1]).map(|(i, j)| g.index(i, j));
    let (Some(from), Some(to)) = (cell([s.robot.start[0], s.robot.start[1]]), cell(s.robot.goal)) else {
        return Ok(false);
    };
    // The start overlaps nothing (validated), but its cell may be within
    // the margin of a wall: search from it regardless.
    closed[from] = false;
    let mut seen = vec![false; g.len()];
    let mut queue = std::collections::VecDeque::from([from]);
    seen[from] = true;
    while let Some(at) = queue.pop_front() {
        if at == to {
            return Ok(true);
        }
        let (i, j) = (at as i64 % width, at as i64 / width);
        for (di, dj) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
            let (ii, jj) = (i + di, j + dj);
            if ii < 0 || jj < 0 || ii >= width || jj >= height {
                continue;
            }
            let next = (jj * width + ii) as usize;
            if !seen[next] && !closed[next] {
                seen[next] = true;
                queue.push_back(next);
            }
        }
    }
    Ok(false)
}

/// Writes `scenario` and its world into `dir` as `<name>.toml` and
/// `<name>_world.toml` (each atomically); returns the scenario file's path.
pub fn write(scenario: &Scenario, dir: &Path) -> Result<PathBuf, SimError> {
    let io = |path: &Path, e: &dyn std::fmt::Display| SimError::Io { path: path.into(), message: e.to_string() };
    std::fs::create_dir_all(dir).map_err(|e| io(dir, &e))?;
    let world_path = dir.join(&scenario.spec.world);
    let path = dir.join(format!("{}.toml", scenario.spec.name));
    let world = toml::to_string(&scenario.world).map_err(|e| io(&world_path, &e))?;
    let spec = toml::to_string(&scenario.spec).map_err(|e| io(&path, &e))?;
    plantnav::atomic_file::write_atomically(&world_path, world.as_bytes()).map_err(|e| io(&world_path, &e))?;
    plantnav::atomic_file::write_atomically(&path, spec.as_bytes()).map_err(|e| io(&path, &e))?;
    Ok(path)
}
