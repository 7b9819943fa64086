//! The static layer: a map_server map written into the master grid.
//!
//! Occupancy 100 → [`LETHAL_OBSTACLE`], 0 → [`FREE_SPACE`], −1 →
//! [`NO_INFORMATION`], values between scale to `v/100 · 254` (nav2's
//! `interpretValue` with `trinary_costmap: false`). Each master cell takes
//! the static cell under its centre, so the map may have another
//! resolution or origin than the costmap.

use std::path::Path;

use super::{
    CellBounds, Costmap2D, CostmapError, CostmapGeometry, FREE_SPACE, LETHAL_OBSTACLE, Layer, LayerContext,
    NO_INFORMATION, OccupancyGridData, load_map_server,
};

/// A fixed map from a file or an occupancy grid.
pub struct StaticLayer {
    grid: OccupancyGridData,
    pending: bool,
}

impl StaticLayer {
    /// A layer over occupancy data.
    pub fn new(grid: OccupancyGridData) -> Self {
        Self { grid, pending: true }
    }

    /// A layer from a map_server YAML file.
    pub fn from_file(yaml_path: &Path) -> Result<Self, CostmapError> {
        Ok(Self::new(load_map_server(yaml_path)?))
    }

    /// The static map's own geometry (handy to size the costmap to it).
    pub fn geometry(&self) -> &CostmapGeometry {
        &self.grid.geometry
    }

    /// nav2 cost of an occupancy value.
    pub fn interpret(value: i8) -> u8 {
        match value {
            v if v < 0 => NO_INFORMATION,
            0 => FREE_SPACE,
            v if v >= 100 => LETHAL_OBSTACLE,
            v => (f64::from(v) / 100.0 * f64::from(LETHAL_OBSTACLE)) as u8,
        }
    }

    fn cost_at(&self, x: f64, y: f64) -> u8 {
        match self.grid.geometry.world_to_cell(x, y) {
            Some((i, j)) => Self::interpret(self.grid.data[self.grid.geometry.index(i, j)]),
            None => NO_INFORMATION,
        }
    }
}

impl Layer for StaticLayer {
    fn name(&self) -> &str {
        "static"
    }

    fn update_bounds(&mut self, ctx: &LayerContext<'_>, bounds: &mut CellBounds) {
        if !self.pending {
            return;
        }
        self.pending = false;
        let s = &self.grid.geometry;
        let (i0, j0) = ctx.geometry.world_to_cell_unbounded(s.origin_x, s.origin_y);
        let (i1, j1) = ctx.geometry.world_to_cell_unbounded(
            s.origin_x + f64::from(s.width) * s.resolution,
            s.origin_y + f64::from(s.height) * s.resolution,
        );
        bounds.union(&CellBounds { min_i: i0, min_j: j0, max_i: i1, max_j: j1 });
    }

    fn update_costs(&mut self, ctx: &LayerContext<'_>, master: &mut Costmap2D, bounds: &CellBounds) {
        for (i, j) in bounds.cells() {
            let (x, y) = ctx.geometry.cell_centre(i, j);
            master.write_max(i, j, self.cost_at(x, y));
        }
    }
}
