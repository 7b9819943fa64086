//! # plantnav
//!
//! Plant-aware navigation for mobile robots in greenhouses and orchards.
//!
//! Per-pixel class probabilities (plant, artificial object, ground) and a
//! traversability probability are lifted with registered depth into a
//! [`VoxelMap`](voxel_map::VoxelMap) with Bayesian fusion, flattened by a
//! stack of nav2-style [`costmap`] layers into a 2D costmap in which
//! traversable plants are passable, and checked for a path by the
//! [`planner`]; the [`navigator`] runs the whole loop. See `docs/DESIGN.md`
//! for the method and the data flow.
//!
//! ```
//! use nalgebra::Point3;
//! use plantnav::camera::{PinholeIntrinsics, optical_pose};
//! use plantnav::costmap::{CostmapGeometry, InflationLayer, LayeredCostmap, PlantLayer};
//! use plantnav::frame::SemanticClass;
//! use plantnav::planner::{PlanOutcome, Planner};
//! use plantnav::synthetic::{LabelledBox, SyntheticScene};
//! use plantnav::voxel_map::{VoxelMap, VoxelMapConfig};
//!
//! // One frame: registered depth, class probabilities and traversability (at
//! // 1/4 resolution), the camera pose. On a robot they come from the sensor
//! // and the scene model; here from a scene with leaves across the way.
//! let camera = PinholeIntrinsics::from_fov(1.5, 320, 240)?;
//! let t_map_camera = optical_pose(Point3::new(0.0, 0.0, 0.6), 0.0, 0.3);
//! let leaves = LabelledBox::new([1.52, -0.6, 0.0], [1.8, 0.6, 0.8], SemanticClass::Plant, 0.9);
//! let frame = SyntheticScene::ground_only().with_box(leaves).render(&camera, &t_map_camera, 4, 0.9, 0.0)?;
//!
//! // Fuse it, flatten it into a costmap, check a path.
//! let mut map = VoxelMap::new(VoxelMapConfig::default())?;
//! map.integrate(&frame)?;
//! let mut costmap = LayeredCostmap::new(CostmapGeometry::new(-1.0, -3.0, 0.05, 120, 120)?);
//! costmap.add_layer(PlantLayer::new(Default::default())).add_layer(InflationLayer::new(Default::default()));
//! costmap.update(&mut map);
//! assert_eq!(costmap.master().cost_at(1.53, 0.0), Some(50)); // a passable plant, not a wall
//!
//! match Planner::default().plan(costmap.master(), (0.5, 0.0), (2.5, 0.0))? {
//!     PlanOutcome::Path(p) => println!("{:.1} m, cost {:.1}", p.length, p.cost),
//!     PlanOutcome::Blocked(b) => println!("blocked by {:?}", b.blocking_cells),
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

pub mod anchors;
pub mod atomic_file;
pub mod camera;
pub mod costmap;
pub mod frame;
pub mod head;
pub mod imprint;
pub mod input_file;
pub mod keyframes;
pub mod log_sink;
pub mod navigator;
pub mod planner;
pub mod progress;
pub mod refine;
pub mod scene_model;
pub mod stats;
pub mod surface;
pub mod synthetic;
pub mod touch;
pub mod voxel_map;

/// The README's code runs as a doctest, so it cannot rot.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
