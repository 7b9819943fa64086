//! A layered 2D costmap as nav2's costmap_2d builds one.
//!
//! A [`Layer`] works in two phases: [`Layer::update_bounds`] says which
//! cells it changed since the last update, then [`Layer::update_costs`]
//! writes its costs into the master grid inside the union of all layers'
//! bounds. The master grid and the update loop never need to know what a
//! layer is. Built in: [`StaticLayer`] (a map_server file), [`PlantLayer`]
//! (the voxel map flattened) and [`InflationLayer`], which runs last.
//!
//! Costs follow nav2: [`FREE_SPACE`] … [`INSCRIBED_INFLATED_OBSTACLE`],
//! [`LETHAL_OBSTACLE`], [`NO_INFORMATION`].

mod inflation;
mod map_io;
mod plant_layer;
mod static_layer;

pub use inflation::{InflationConfig, InflationLayer};
pub use map_io::{MapIoError, MapMode, MapServerYaml, load_map_server, save_map_server};
pub use plant_layer::{CellEvidence, PlantLayer, PlantLayerConfig};
pub use static_layer::StaticLayer;

use crate::voxel_map::VoxelMap;

/// Nothing in the way.
pub const FREE_SPACE: u8 = 0;
/// The robot's centre here puts its inscribed circle on an obstacle.
pub const INSCRIBED_INFLATED_OBSTACLE: u8 = 253;
/// An obstacle.
pub const LETHAL_OBSTACLE: u8 = 254;
/// Never observed.
pub const NO_INFORMATION: u8 = 255;

/// The most cells a costmap may hold (256 Mi cells: 256 MiB per grid).
pub const MAX_CELLS: u64 = 1 << 28;

/// What is wrong with a costmap's geometry or a map file.
#[derive(Debug, thiserror::Error)]
pub enum CostmapError {
    /// Resolution zero, negative or not finite.
    #[error("costmap resolution {0} must be positive and finite")]
    BadResolution(f64),
    /// Origin not finite.
    #[error("costmap origin ({0}, {1}) must be finite")]
    BadOrigin(f64, f64),
    /// Width or height zero.
    #[error("costmap size {0}x{1} has no cells")]
    Empty(u32, u32),
    /// Too many cells for memory.
    #[error("costmap of {width}x{height} = {cells} cells exceeds the limit of {MAX_CELLS} cells")]
    TooLarge {
        /// Cells along x.
        width: u32,
        /// Cells along y.
        height: u32,
        /// width × height.
        cells: u64,
    },
    /// A layer setting is out of range.
    #[error("invalid layer configuration: {0}")]
    BadConfig(String),
    /// Reading or writing a map_server file failed.
    #[error(transparent)]
    MapIo(#[from] MapIoError),
}

/// Where the grid lies: cell `(i, j)` covers
/// `[origin_x + i·res, origin_x + (i+1)·res) × [origin_y + j·res, …)` in the
/// map frame, stored row-major from the lowest y (as nav2 and
/// `nav_msgs/OccupancyGrid`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostmapGeometry {
    /// x of the grid's lower-left corner, metres.
    pub origin_x: f64,
    /// y of the grid's lower-left corner, metres.
    pub origin_y: f64,
    /// Cell edge, metres.
    pub resolution: f64,
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
}

impl CostmapGeometry {
    /// Checked constructor.
    pub fn new(origin_x: f64, origin_y: f64, resolution: f64, width: u32, height: u32) -> Result<Self, CostmapError> {
        let g = Self { origin_x, origin_y, resolution, width, height };
        g.validate()?;
        Ok(g)
    }

    /// Checks resolution, origin and size.
    pub fn validate(&self) -> Result<(), CostmapError> {
        if !(self.resolution.is_finite() && self.resolution > 0.0) {
            return Err(CostmapError::BadResolution(self.resolution));
        }
        if !(self.origin_x.is_finite() && self.origin_y.is_finite()) {
            return Err(CostmapError::BadOrigin(self.origin_x, self.origin_y));
        }
        if self.width == 0 || self.height == 0 {
            return Err(CostmapError::Empty(self.width, self.height));
        }
        let cells = u64::from(self.width) * u64::from(self.height);
        if cells > MAX_CELLS {
            return Err(CostmapError::TooLarge { width: self.width, height: self.height, cells });
        }
        Ok(())
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Whether the grid has no cells (never, once validated).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The cell holding world point `(x, y)`, if inside.
    pub fn world_to_cell(&self, x: f64, y: f64) -> Option<(u32, u32)> {
        let (i, j) = self.world_to_cell_unbounded(x, y);
        (i >= 0 && j >= 0 && i < i64::from(self.width) && j < i64::from(self.height)).then_some((i as u32, j as u32))
    }

    /// The (possibly outside) cell index of world point `(x, y)`.
    pub fn world_to_cell_unbounded(&self, x: f64, y: f64) -> (i64, i64) {
        (((x - self.origin_x) / self.resolution).floor() as i64, ((y - self.origin_y) / self.resolution).floor() as i64)
    }

    /// Centre of cell `(i, j)`, metres.
    pub fn cell_centre(&self, i: u32, j: u32) -> (f64, f64) {
        (self.origin_x + (f64::from(i) + 0.5) * self.resolution, self.origin_y + (f64::from(j) + 0.5) * self.resolution)
    }

    /// Row-major index of cell `(i, j)`.
    pub fn index(&self, i: u32, j: u32) -> usize {
        j as usize * self.width as usize + i as usize
    }

    /// All cells.
    pub fn full_bounds(&self) -> CellBounds {
        CellBounds { min_i: 0, min_j: 0, max_i: i64::from(self.width) - 1, max_j: i64::from(self.height) - 1 }
    }
}

/// An inclusive box of cell indices; empty when `min > max` on an axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CellBounds {
    /// Smallest i.
    pub min_i: i64,
    /// Smallest j.
    pub min_j: i64,
    /// Largest i (inclusive).
    pub max_i: i64,
    /// Largest j (inclusive).
    pub max_j: i64,
}

impl CellBounds {
    /// No cells.
    pub const EMPTY: CellBounds = CellBounds { min_i: i64::MAX, min_j: i64::MAX, max_i: i64::MIN, max_j: i64::MIN };

    /// Whether the box holds no cell.
    pub fn is_empty(&self) -> bool {
        self.min_i > self.max_i || self.min_j > self.max_j
    }

    /// Grows the box to hold cell `(i, j)`.
    pub fn include(&mut self, i: i64, j: i64) {
        self.min_i = self.min_i.min(i);
        self.min_j = self.min_j.min(j);
        self.max_i = self.max_i.max(i);
        self.max_j = self.max_j.max(j);
    }

    /// Grows the box to hold `other`.
    pub fn union(&mut self, other: &CellBounds) {
        if !other.is_empty() {
            self.include(other.min_i, other.min_j);
            self.include(other.max_i, other.max_j);
        }
    }

    /// The box grown by `n` cells on every side (empty stays empty).
    pub fn grown(&self, n: i64) -> CellBounds {
        if self.is_empty() {
            return *self;
        }
        CellBounds { min_i: self.min_i - n, min_j: self.min_j - n, max_i: self.max_i + n, max_j: self.max_j + n }
    }

    /// The box clipped to the grid.
    pub fn clipped(&self, g: &CostmapGeometry) -> CellBounds {
        let c = CellBounds {
            min_i: self.min_i.max(0),
            min_j: self.min_j.max(0),
            max_i: self.max_i.min(i64::from(g.width) - 1),
            max_j: self.max_j.min(i64::from(g.height) - 1),
        };
        if c.is_empty() { CellBounds::EMPTY } else { c }
    }

    /// Cells in the box, row by row. Call on clipped bounds only.
    pub fn cells(&self) -> impl Iterator<Item = (u32, u32)> + use<> {
        let b = *self;
        (b.min_j..=b.max_j).flat_map(move |j| (b.min_i..=b.max_i).map(move |i| (i as u32, j as u32)))
    }

    /// Number of cells in the box.
    pub fn count(&self) -> u64 {
        if self.is_empty() { 0 } else { ((self.max_i - self.min_i + 1) * (self.max_j - self.min_j + 1)) as u64 }
    }
}

/// A grid of nav2 costs.
#[derive(Debug, Clone, PartialEq)]
pub struct Costmap2D {
    geometry: CostmapGeometry,
    costs: Vec<u8>,
}

impl Costmap2D {
    /// A grid filled with `value`.
    pub fn new(geometry: CostmapGeometry, value: u8) -> Self {
        Self { geometry, costs: vec![value; geometry.len()] }
    }

    /// The grid's geometry.
    pub fn geometry(&self) -> &CostmapGeometry {
        &self.geometry
    }

    /// Cost of cell `(i, j)`; the caller keeps inside the grid.
    pub fn cost(&self, i: u32, j: u32) -> u8 {
        self.costs[self.geometry.index(i, j)]
    }

    /// Cost at a world point, `None` outside.
    pub fn cost_at(&self, x: f64, y: f64) -> Option<u8> {
        self.geometry.world_to_cell(x, y).map(|(i, j)| self.cost(i, j))
    }

    /// Sets the cost of cell `(i, j)`.
    pub fn set_cost(&mut self, i: u32, j: u32, cost: u8) {
        let k = self.geometry.index(i, j);
        self.costs[k] = cost;
    }

    /// The row-major costs.
    pub fn costs(&self) -> &[u8] {
        &self.costs
    }

    /// Sets every cell in `bounds` (clipped) to `value`.
    pub fn reset(&mut self, bounds: &CellBounds, value: u8) {
        let b = bounds.clipped(&self.geometry);
        if b.is_empty() {
            return;
        }
        for j in b.min_j..=b.max_j {
            let row = self.geometry.index(b.min_i as u32, j as u32);
            self.costs[row..=row + (b.max_i - b.min_i) as usize].fill(value);
        }
    }

    /// nav2's `updateWithMax`: a layer's cost wins when higher, never when it
    /// is [`NO_INFORMATION`], always when the master has none.
    pub fn write_max(&mut self, i: u32, j: u32, cost: u8) {
        if cost == NO_INFORMATION {
            return;
        }
        let k = self.geometry.index(i, j);
        let old = self.costs[k];
        if old == NO_INFORMATION || old < cost {
            self.costs[k] = cost;
        }
    }

    /// The grid as a picture for people: RGB bytes row by row, top row =
    /// highest y; white free, green passable, pink to red rising cost, red
    /// inscribed, black lethal, grey unknown.
    pub fn to_rgb(&self) -> Vec<u8> {
        let g = &self.geometry;
        let mut out = Vec::with_capacity(g.len() * 3);
        for row in 0..g.height {
            for i in 0..g.width {
                out.extend(match self.cost(i, g.height - 1 - row) {
                    FREE_SPACE => [255, 255, 255],
                    NO_INFORMATION => [128, 128, 128],
                    LETHAL_OBSTACLE => [0, 0, 0],
                    INSCRIBED_INFLATED_OBSTACLE => [200, 60, 60],
                    c if c <= 60 => [150, 220, 150],
                    c => [255, 255 - c, 255 - c],
                });
            }
        }
        out
    }

    /// The grid as a `nav_msgs/OccupancyGrid` would carry it, through
    /// nav2's translation table (0 → 0, 1..252 → 1..98, 253 → 99, 254 → 100,
    /// 255 → −1).
    pub fn to_occupancy_grid(&self) -> OccupancyGridData {
        OccupancyGridData { geometry: self.geometry, data: self.costs.iter().map(|&c| cost_to_occupancy(c)).collect() }
    }
}

/// nav2's costmap-to-OccupancyGrid translation of one cost.
pub fn cost_to_occupancy(cost: u8) -> i8 {
    match cost {
        FREE_SPACE => 0,
        INSCRIBED_INFLATED_OBSTACLE => 99,
        LETHAL_OBSTACLE => 100,
        NO_INFORMATION => -1,
        c => (1 + (97 * (i32::from(c) - 1)) / 251) as i8,
    }
}

/// The content of a `nav_msgs/OccupancyGrid`: occupancy 0..100, −1 unknown,
/// row-major from the lowest y.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGridData {
    /// Origin, resolution and size (the message's `info`; origin yaw 0).
    pub geometry: CostmapGeometry,
    /// Occupancy per cell.
    pub data: Vec<i8>,
}

/// What a layer may read while updating.
pub struct LayerContext<'a> {
    /// The master grid's geometry.
    pub geometry: &'a CostmapGeometry,
    /// The voxel map, if this costmap is fed by one.
    pub voxel_map: Option<&'a VoxelMap>,
    /// Voxel columns (x, y keys) changed since the previous update.
    pub changed_columns: &'a [(i32, i32)],
}

/// One layer of the costmap (nav2's `costmap_2d::Layer`).
pub trait Layer: Send {
    /// The layer's name, for logs.
    fn name(&self) -> &str;

    /// Phase 1: grow `bounds` by the cells this layer changed since the last
    /// update (or, for layers that spread costs, by how far they spread).
    fn update_bounds(&mut self, ctx: &LayerContext<'_>, bounds: &mut CellBounds);

    /// Phase 2: write this layer's costs into `master` inside `bounds`
    /// (already clipped to the grid; reset to [`NO_INFORMATION`] before the
    /// first layer writes).
    fn update_costs(&mut self, ctx: &LayerContext<'_>, master: &mut Costmap2D, bounds: &CellBounds);
}

/// The master grid and its layers, updated in order.
pub struct LayeredCostmap {
    master: Costmap2D,
    layers: Vec<Box<dyn Layer>>,
}

impl LayeredCostmap {
    /// A costmap with no layers, every cell [`NO_INFORMATION`].
    pub fn new(geometry: CostmapGeometry) -> Self {
        Self { master: Costmap2D::new(geometry, NO_INFORMATION), layers: Vec::new() }
    }

    /// Appends a layer; layers run in the order added, so add inflation last.
    pub fn add_layer(&mut self, layer: impl Layer + 'static) -> &mut Self {
        self.layers.push(Box::new(layer));
        self
    }

    /// The layers' names, in order.
    pub fn layer_names(&self) -> Vec<&str> {
        self.layers.iter().map(|l| l.name()).collect()
    }

    /// The combined grid.
    pub fn master(&self) -> &Costmap2D {
        &self.master
    }

    /// Runs both phases over every layer, reading (and draining the changed
    /// columns of) `voxel_map`. Returns the cells recomputed.
    pub fn update(&mut self, voxel_map: &mut VoxelMap) -> CellBounds {
        let changed = voxel_map.take_dirty_columns();
        self.run(Some(voxel_map), &changed)
    }

    /// Like [`update`](Self::update), with the changed columns already
    /// drained from the map (by a caller who needs them too).
    pub fn update_columns(&mut self, voxel_map: &VoxelMap, changed: &[(i32, i32)]) -> CellBounds {
        self.run(Some(voxel_map), changed)
    }

    /// Runs both phases without a voxel map (static and user layers only).
    pub fn update_without_map(&mut self) -> CellBounds {
        self.run(None, &[])
    }

    fn run(&mut self, voxel_map: Option<&VoxelMap>, changed: &[(i32, i32)]) -> CellBounds {
        let geometry = *self.master.geometry();
        let ctx = LayerContext { geometry: &geometry, voxel_map, changed_columns: changed };
        let mut bounds = CellBounds::EMPTY;
        for layer in &mut self.layers {
            layer.update_bounds(&ctx, &mut bounds);
        }
        let bounds = bounds.clipped(&geometry);
        if bounds.is_empty() {
            return bounds;
        }
        self.master.reset(&bounds, NO_INFORMATION);
        for layer in &mut self.layers {
            layer.update_costs(&ctx, &mut self.master, &bounds);
        }
        bounds
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geometry_errors_are_named() {
        assert!(matches!(CostmapGeometry::new(0.0, 0.0, 0.0, 10, 10), Err(CostmapError::BadResolution(_))));
        assert!(matches!(CostmapGeometry::new(0.0, 0.0, -1.0, 10, 10), Err(CostmapError::BadResolution(_))));
        assert!(matches!(CostmapGeometry::new(f64::NAN, 0.0, 0.05, 10, 10), Err(CostmapError::BadOrigin(..))));
        assert!(matches!(CostmapGeometry::new(0.0, 0.0, 0.05, 0, 10), Err(CostmapError::Empty(..))));
        let e = CostmapGeometry::new(0.0, 0.0, 0.001, 100_000, 100_000).unwrap_err();
        assert!(matches!(e, CostmapError::TooLarge { .. }), "{e}");
    }

    #[test]
    fn translation_table_matches_nav2() {
        assert_eq!(cost_to_occupancy(FREE_SPACE), 0);
        assert_eq!(cost_to_occupancy(1), 1);
        assert_eq!(cost_to_occupancy(50), 19);
        assert_eq!(cost_to_occupancy(252), 98);
        assert_eq!(cost_to_occupancy(INSCRIBED_INFLATED_OBSTACLE), 99);
        assert_eq!(cost_to_occupancy(LETHAL_OBSTACLE), 100);
        assert_eq!(cost_to_occupancy(NO_INFORMATION), -1);
    }

    #[test]
    fn write_max_follows_nav2() {
        let g = CostmapGeometry::new(0.0, 0.0, 1.0, 2, 1).unwrap();
        let mut m = Costmap2D::new(g, NO_INFORMATION);
        m.write_max(0, 0, 10);
        assert_eq!(m.cost(0, 0), 10);
        m.write_max(0, 0, NO_INFORMATION);
        assert_eq!(m.cost(0, 0), 10);
        m.write_max(0, 0, 5);
        assert_eq!(m.cost(0, 0), 10);
        m.write_max(0, 0, LETHAL_OBSTACLE);
        assert_eq!(m.cost(0, 0), LETHAL_OBSTACLE);
    }

    #[test]
    fn bounds_clip_grow_and_count() {
        let g = CostmapGeometry::new(0.0, 0.0, 1.0, 10, 10).unwrap();
        let mut b = CellBounds::EMPTY;
        assert!(b.is_empty() && b.grown(3).is_empty());
        b.include(1, 2);
        let c = b.grown(3).clipped(&g);
        assert_eq!(c, CellBounds { min_i: 0, min_j: 0, max_i: 4, max_j: 5 });
        assert_eq!(c.count(), 30);
        assert_eq!(c.cells().count(), 30);
        assert!(CellBounds { min_i: 20, min_j: 0, max_i: 30, max_j: 3 }.clipped(&g).is_empty());
    }
}
