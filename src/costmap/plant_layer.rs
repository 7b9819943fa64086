//! The plant-aware layer: voxel columns flattened into costs.
//!
//! Each cell looks at the occupied voxels (with at least `min_hits` depth
//! returns) of the columns it overlaps, between `min_observed_z` and
//! `robot_height`:
//! - a voxel where the robot's body met something rigid
//!   ([`crate::voxel_map::Voxel::contact`]), hits or not →
//!   [`LETHAL_OBSTACLE`], whatever its class;
//! - nothing observed → [`NO_INFORMATION`];
//! - voxels only below `ground_clearance`, or ground-class voxels → [`FREE_SPACE`],
//!   except a voxel of the floor layer (centre above 0) the head calls an
//!   artificial object: the foot of a pot or box hidden under leaves is
//!   [`LETHAL_OBSTACLE`] (floor returns are called ground);
//! - in the band `[ground_clearance, robot_height]`, a plant whose fused
//!   traversability is at least `traversable_threshold` → `passable_cost`;
//! - any other occupied voxel in the band (an artificial object, a plant
//!   with low traversability, a detected person, a voxel on a flat face
//!   whatever its class) → [`LETHAL_OBSTACLE`].
//!
//! The worst voxel decides. Only cells over changed columns are recomputed.

use serde::{Deserialize, Serialize};

use super::{CellBounds, Costmap2D, CostmapGeometry, FREE_SPACE, LETHAL_OBSTACLE, Layer, LayerContext, NO_INFORMATION};
use crate::frame::SemanticClass;
use crate::voxel_map::{VoxelKey, VoxelMap};

/// Plant layer settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantLayerConfig {
    /// Voxels whose centre is below this height are floor evidence, never obstacles, metres.
    pub ground_clearance: f64,
    /// Voxels whose centre is above this height cannot touch the robot, metres.
    pub robot_height: f64,
    /// Voxels whose centre is below this height are ignored (holes, noise), metres.
    pub min_observed_z: f64,
    /// Cost of a cell the robot may push through (traversable plant), 1..=252.
    pub passable_cost: u8,
    /// Fused traversability at or above which a plant voxel is passable.
    pub traversable_threshold: f64,
    /// A voxel counts once at least this many depth returns fell in it, so
    /// a single stray return (a flying pixel, a noisy depth) cannot close
    /// an aisle. Real surfaces collect several returns per frame.
    pub min_hits: u32,
    /// A voxel where a detected person was seen is lethal until the map
    /// has seen it this long without them, seconds (see `Frame::people`).
    pub person_memory_s: f64,
}

impl Default for PlantLayerConfig {
    fn default() -> Self {
        Self {
            ground_clearance: 0.05,
            robot_height: 1.0,
            min_observed_z: -0.25,
            passable_cost: 50,
            traversable_threshold: 0.5,
            min_hits: 2,
            person_memory_s: 1.0,
        }
    }
}

impl PlantLayerConfig {
    /// Checks the band and the cost.
    pub fn validate(&self) -> Result<(), String> {
        let (lo, gc, hi) = (self.min_observed_z, self.ground_clearance, self.robot_height);
        if !(lo.is_finite() && gc.is_finite() && hi.is_finite() && lo <= gc && gc < hi) {
            return Err(format!(
                "need min_observed_z ({lo}) <= ground_clearance ({gc}) < robot_height ({hi}), all finite"
            ));
        }
        if !(1..=252).contains(&self.passable_cost) {
            return Err(format!("passable_cost = {} must be in 1..=252", self.passable_cost));
        }
        if !(0.0..=1.0).contains(&self.traversable_threshold) {
            return Err(format!("traversable_threshold = {} must be in [0, 1]", self.traversable_threshold));
        }
        if !(self.person_memory_s.is_finite() && self.person_memory_s >= 0.0) {
            return Err(format!("person_memory_s = {} must be finite and >= 0", self.person_memory_s));
        }
        Ok(())
    }
}

/// The voxels behind one cell's cost ([`PlantLayer::explain_cell`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CellEvidence {
    /// Occupied voxels in the band that are not plant (artificial objects).
    pub artificial: usize,
    /// Plant voxels in the band below the traversability threshold.
    pub untraversable_plant: usize,
    /// The lowest fused traversability among those (1 when none).
    pub min_traversability: f64,
    /// Voxels where a detected person was seen (lethal whatever their class).
    pub person: usize,
    /// Voxels on a flat face ([`crate::voxel_map::Voxel::on_flat_face`]):
    /// lethal whatever their class, and no touch changes them.
    pub flat_face: usize,
    /// Traversable plant voxels.
    pub passable_plant: usize,
    /// Ground voxels and voxels below the ground clearance.
    pub free: usize,
    /// Voxels of the floor layer (above the floor, below the ground
    /// clearance) the head calls an artificial object: the foot of a pot or
    /// a box under the leaves. Lethal, and never marked by a hand.
    pub floor_object: usize,
    /// Voxels where the robot's body met something rigid
    /// ([`crate::voxel_map::Voxel::contact`]): lethal for good.
    pub contact: usize,
    /// The voxels that make the cell lethal.
    pub lethal_keys: Vec<VoxelKey>,
}

/// The plant-aware voxel layer.
pub struct PlantLayer {
    config: PlantLayerConfig,
    costs: Option<Costmap2D>,
}

impl PlantLayer {
    /// A layer with these settings, taken as they are; use
    /// [`PlantLayer::try_new`] for settings from users or files.
    pub fn new(config: PlantLayerConfig) -> Self {
        Self { config, costs: None }
    }

    /// A layer from checked settings.
    pub fn try_new(config: PlantLayerConfig) -> Result<Self, super::CostmapError> {
        config.validate().map_err(super::CostmapError::BadConfig)?;
        Ok(Self::new(config))
    }

    /// The layer's own grid (before combination), once it has been updated.
    pub fn costs(&self) -> Option<&Costmap2D> {
        self.costs.as_ref()
    }

    /// Cost of one cell from the voxel columns under it.
    pub fn cell_cost(&self, map: &VoxelMap, g: &CostmapGeometry, i: u32, j: u32) -> u8 {
        let mut cost = NO_INFORMATION;
        self.for_each_counted_voxel(map, g, (i, j), |_, _, c| {
            cost = if cost == NO_INFORMATION { c } else { cost.max(c) };
            c != LETHAL_OBSTACLE
        });
        cost
    }

    /// What makes one cell cost what it does: the counted voxels by verdict.
    pub fn explain_cell(&self, map: &VoxelMap, g: &CostmapGeometry, i: u32, j: u32) -> CellEvidence {
        let mut e = CellEvidence { min_traversability: 1.0, ..Default::default() };
        let memory = self.config.person_memory_s;
        self.for_each_counted_voxel(map, g, (i, j), |key, v, c| {
            let floor = map.centre_of(key).z < self.config.ground_clearance;
            match (c, v.class()) {
                (LETHAL_OBSTACLE, _) if v.contact() => e.contact += 1,
                (LETHAL_OBSTACLE, _) if floor => e.floor_object += 1,
                (LETHAL_OBSTACLE, _) if v.shows_person(memory) => e.person += 1,
                (LETHAL_OBSTACLE, _) if v.on_flat_face() => e.flat_face += 1,
                (LETHAL_OBSTACLE, SemanticClass::Plant) => {
                    e.untraversable_plant += 1;
                    e.min_traversability = e.min_traversability.min(v.traversability());
                }
                (LETHAL_OBSTACLE, _) => e.artificial += 1,
                (FREE_SPACE, _) => e.free += 1,
                _ => e.passable_plant += 1,
            }
            if c == LETHAL_OBSTACLE {
                e.lethal_keys.push(key);
            }
            true
        });
        e
    }

    /// Calls `visit(key, voxel, cost)` for every voxel that counts towards
    /// the cell (occupied, enough hits, in the band) until it returns `false`.
    fn for_each_counted_voxel(
        &self,
        map: &VoxelMap,
        g: &CostmapGeometry,
        (i, j): (u32, u32),
        mut visit: impl FnMut(VoxelKey, &crate::voxel_map::Voxel, u8) -> bool,
    ) {
        let s = map.voxel_size();
        let x0 = g.origin_x + f64::from(i) * g.resolution;
        let y0 = g.origin_y + f64::from(j) * g.resolution;
        let eps = 1e-9 * s;
        let kx = ((x0 / s).floor() as i32, ((x0 + g.resolution - eps) / s).floor() as i32);
        let ky = ((y0 / s).floor() as i32, ((y0 + g.resolution - eps) / s).floor() as i32);
        let kz = ((self.config.min_observed_z / s).floor() as i32, (self.config.robot_height / s).floor() as i32);
        let occupied = map.config().sensor.occupied_threshold;
        for x in kx.0..=kx.1 {
            for y in ky.0..=ky.1 {
                for z in kz.0..=kz.1 {
                    let key = VoxelKey::new(x, y, z);
                    let Some(v) = map.get(key) else { continue };
                    let contact = v.contact();
                    if !contact && (v.occupancy() <= occupied || v.hits() < self.config.min_hits) {
                        continue;
                    }
                    let zc = (f64::from(z) + 0.5) * s;
                    if zc < self.config.min_observed_z || zc > self.config.robot_height {
                        continue;
                    }
                    let c = if contact {
                        // The body met it: no label and no ray outweighs that.
                        LETHAL_OBSTACLE
                    } else if zc < self.config.ground_clearance {
                        // The floor layer is floor evidence, unless what
                        // returned there looks like an object: the foot of
                        // a pot or a box hidden under leaves.
                        if zc > 0.0 && v.class() == SemanticClass::ArtificialObject {
                            LETHAL_OBSTACLE
                        } else {
                            FREE_SPACE
                        }
                    } else if v.shows_person(self.config.person_memory_s) || v.on_flat_face() {
                        // A person, or the face of something made: whatever
                        // the head calls it now, or after a refinement.
                        LETHAL_OBSTACLE
                    } else {
                        match v.class() {
                            SemanticClass::Ground => FREE_SPACE,
                            SemanticClass::Plant if v.traversability() >= self.config.traversable_threshold => {
                                self.config.passable_cost
                            }
                            _ => LETHAL_OBSTACLE,
                        }
                    };
                    if !visit(key, v, c) {
                        return;
                    }
                }
            }
        }
    }

    /// The cells (inclusive index range, unclipped) a voxel column overlaps.
    fn column_cells(g: &CostmapGeometry, s: f64, (cx, cy): (i32, i32)) -> CellBounds {
        let eps = 1e-9 * s;
        let (x0, y0) = (f64::from(cx) * s, f64::from(cy) * s);
        let (i0, j0) = g.world_to_cell_unbounded(x0, y0);
        let (i1, j1) = g.world_to_cell_unbounded(x0 + s - eps, y0 + s - eps);
        CellBounds { min_i: i0, min_j: j0, max_i: i1, max_j: j1 }
    }
}

impl Layer for PlantLayer {
    fn name(&self) -> &str {
        "plant"
    }

    fn update_bounds(&mut self, ctx: &LayerContext<'_>, bounds: &mut CellBounds) {
        let g = ctx.geometry;
        let Some(map) = ctx.voxel_map else { return };
        let first = self.costs.as_ref().is_none_or(|c| c.geometry() != g);
        if first {
            self.costs = Some(Costmap2D::new(*g, NO_INFORMATION));
        }
        let mut costs = self.costs.take().expect("set above");
        let mut touched = CellBounds::EMPTY;
        let mut recompute = |b: CellBounds, costs: &mut Costmap2D| {
            let b = b.clipped(g);
            for (i, j) in b.cells() {
                costs.set_cost(i, j, self.cell_cost(map, g, i, j));
            }
            touched.union(&b);
        };
        if first {
            // A new grid: every column the map holds.
            let mut cols: Vec<_> = map.iter().map(|(k, _)| k.column()).collect();
            cols.sort_unstable();
            cols.dedup();
            for c in cols {
                recompute(Self::column_cells(g, map.voxel_size(), c), &mut costs);
            }
        } else {
            for &c in ctx.changed_columns {
                recompute(Self::column_cells(g, map.voxel_size(), c), &mut costs);
            }
        }
        self.costs = Some(costs);
        bounds.union(&touched);
    }

    fn update_costs(&mut self, _ctx: &LayerContext<'_>, master: &mut Costmap2D, bounds: &CellBounds) {
        let Some(costs) = &self.costs else { return };
        for (i, j) in bounds.cells() {
            master.write_max(i, j, costs.cost(i, j));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::one_hot;
    use crate::voxel_map::{MapStamp, Voxel, VoxelMapConfig};

    /// A map with one artificial-object voxel at 0.5 m over cell (0, 0), hit `hits` times.
    fn map_with_obstacle(hits: u32) -> VoxelMap {
        let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
        let cfg = *map.config();
        let mut v = Voxel::unobserved(MapStamp::default());
        for _ in 0..3 {
            v.fuse_occupancy(true, &cfg.sensor);
            v.fuse_class(&one_hot(SemanticClass::ArtificialObject, 0.9), &cfg.sensor);
        }
        v.add_hits(hits, 0, MapStamp::default());
        map.insert(VoxelKey::new(0, 0, 10), v).unwrap();
        map
    }

    #[test]
    fn a_flat_face_is_lethal_whatever_the_head_calls_it() {
        let g = CostmapGeometry::new(0.0, 0.0, 0.05, 2, 2).unwrap();
        let layer = PlantLayer::new(PlantLayerConfig::default());
        let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
        let cfg = *map.config();
        let mut v = Voxel::unobserved(MapStamp::default());
        for _ in 0..3 {
            v.fuse_occupancy(true, &cfg.sensor);
            v.fuse_class(&one_hot(SemanticClass::Plant, 0.9), &cfg.sensor);
            v.fuse_traversability(0.9, &cfg.sensor);
        }
        v.add_hits(3, 0, MapStamp::default());
        map.insert(VoxelKey::new(0, 0, 10), v).unwrap();
        assert_eq!(layer.cell_cost(&map, &g, 0, 0), PlantLayerConfig::default().passable_cost);
        let on_face = [map.centre_of(VoxelKey::new(0, 0, 10))];
        assert_eq!(map.add_flat_faces(&on_face), 0, "one frame is not enough");
        assert_eq!(map.add_flat_faces(&[on_face[0], on_face[0]]), 1, "each voxel counts once a frame");
        assert_eq!(layer.cell_cost(&map, &g, 0, 0), LETHAL_OBSTACLE);
        let e = layer.explain_cell(&map, &g, 0, 0);
        assert_eq!((e.flat_face, e.passable_plant, e.untraversable_plant), (1, 0, 0));
    }

    #[test]
    fn a_single_stray_return_does_not_block() {
        let g = CostmapGeometry::new(0.0, 0.0, 0.05, 2, 2).unwrap();
        let layer = PlantLayer::new(PlantLayerConfig::default());
        assert_eq!(layer.cell_cost(&map_with_obstacle(1), &g, 0, 0), NO_INFORMATION);
        assert_eq!(layer.cell_cost(&map_with_obstacle(2), &g, 0, 0), LETHAL_OBSTACLE);
        let strict = PlantLayer::new(PlantLayerConfig { min_hits: 1, ..Default::default() });
        assert_eq!(strict.cell_cost(&map_with_obstacle(1), &g, 0, 0), LETHAL_OBSTACLE);
    }

    #[test]
    fn the_foot_of_an_object_under_the_leaves_is_lethal_the_floor_is_not() {
        // Passable plant at 0.5 m over the cell; in the floor layer below
        // (0..5 cm) either the floor or the foot of a pot.
        let g = CostmapGeometry::new(0.0, 0.0, 0.05, 2, 2).unwrap();
        let layer = PlantLayer::new(PlantLayerConfig::default());
        let with_floor_layer = |class: SemanticClass, z: i32| {
            let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
            let cfg = *map.config();
            let voxel = |class| {
                let mut v = Voxel::unobserved(MapStamp::default());
                for _ in 0..3 {
                    v.fuse_occupancy(true, &cfg.sensor);
                    v.fuse_class(&one_hot(class, 0.9), &cfg.sensor);
                    v.fuse_traversability(0.9, &cfg.sensor);
                }
                v.add_hits(3, 0, MapStamp::default());
                v
            };
            map.insert(VoxelKey::new(0, 0, 10), voxel(SemanticClass::Plant)).unwrap();
            map.insert(VoxelKey::new(0, 0, z), voxel(class)).unwrap();
            map
        };
        let passable = PlantLayerConfig::default().passable_cost;
        assert_eq!(layer.cell_cost(&with_floor_layer(SemanticClass::Ground, 0), &g, 0, 0), passable);
        let pot = with_floor_layer(SemanticClass::ArtificialObject, 0);
        assert_eq!(layer.cell_cost(&pot, &g, 0, 0), LETHAL_OBSTACLE);
        let e = layer.explain_cell(&pot, &g, 0, 0);
        assert_eq!((e.floor_object, e.artificial, e.passable_plant), (1, 0, 1));
        // Below the floor plane only floor returns land (depth noise).
        assert_eq!(layer.cell_cost(&with_floor_layer(SemanticClass::ArtificialObject, -1), &g, 0, 0), passable);
    }
}
