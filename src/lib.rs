//! # plantnav
//!
//! Plant-aware navigation for mobile robots in greenhouses and orchards.
//!
//! Per-pixel class probabilities (plant, artificial object, ground) and a
//! traversability probability are lifted with registered depth into a
//! [`VoxelMap`](voxel_map::VoxelMap) with Bayesian fusion, flattened by a
//! stack of nav2-style [`costmap`] layers into a 2D costmap in which
//! traversable plants are passable, and checked for a path by the
//! [`planner`]. See `DESIGN.md` for the method and the data flow.
//!
//! ```
//! use nalgebra::{Isometry3, UnitQuaternion, Vector3};
//! use plantnav::camera::{DepthImage, PinholeIntrinsics};
//! use plantnav::costmap::{CostmapGeometry, InflationLayer, LayeredCostmap, PlantLayer};
//! use plantnav::frame::{Frame, SemanticClass, SemanticImage};
//! use plantnav::planner::{Planner, PlannerConfig};
//! use plantnav::voxel_map::{VoxelMap, VoxelMapConfig};
//!
//! // A camera 0.5 m up, looking along +x at flat ground.
//! let k = PinholeIntrinsics::from_fov(1.2, 64, 48)?;
//! let t_map_camera = Isometry3::from_parts(
//!     Vector3::new(0.0, 0.0, 0.5).into(),
//!     UnitQuaternion::from_euler_angles(-std::f64::consts::FRAC_PI_2 - 0.4, 0.0, -std::f64::consts::FRAC_PI_2),
//! );
//! let depth = DepthImage::new(64, 48, vec![f32::NAN; 64 * 48])?; // fill from your sensor
//! let semantics = SemanticImage::uniform(16, 12, SemanticClass::Ground, 0.9, 0.5)?; // 1/4 resolution
//! let frame = Frame { depth, intrinsics: k, t_map_camera, semantics, stamp: 0.0 };
//!
//! let mut map = VoxelMap::new(VoxelMapConfig::default())?;
//! map.integrate(&frame)?;
//!
//! let geometry = CostmapGeometry::new(-5.0, -5.0, 0.05, 200, 200)?;
//! let mut costmap = LayeredCostmap::new(geometry);
//! costmap.add_layer(PlantLayer::new(Default::default()));
//! costmap.add_layer(InflationLayer::new(Default::default()));
//! costmap.update(&mut map)?;
//!
//! let planner = Planner::new(PlannerConfig::default());
//! let result = planner.plan(costmap.master(), (0.0, 0.0), (3.0, 0.0))?;
//! println!("path found: {}", result.is_path());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod camera;
pub mod costmap;
pub mod frame;
pub mod planner;
pub mod synthetic;
pub mod voxel_map;
