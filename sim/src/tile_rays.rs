//! The camera's rays a tile at a time. The rays through one small tile of
//! pixels share a narrow pyramid from the camera; the primitives whose
//! boxes meet it are found once for the tile (through the world's BVH)
//! and sorted by how near they can be. Each ray then tests only those, in
//! that order, and stops at the first box that lies beyond its nearest
//! hit so far. The hit is [`World::cast_ray`]'s exactly (same nearest
//! primitive, same tie rule: equal distances go to the lower index); it
//! costs about half as much, because a BVH walk per ray revisits the same
//! nodes for every pixel of a tile.

use nalgebra::{Point3, Vector3};
use parry3d_f64::partitioning::TraversalAction;
use parry3d_f64::query::Ray;

use crate::world::{RayHit, World, slab};

/// Rounding slack on distances compared with a box, metres: the box tests
/// are conservative by this much, so no tie is lost to rounding.
const SLACK: f64 = 1e-9;

/// The primitives one tile's rays can hit, nearest bound first.
#[derive(Debug, Default)]
pub struct TileRays {
    origin: Point3<f64>,
    max_toi: f64,
    /// (distance from the camera to the box, primitive index).
    candidates: Vec<(f64, u32)>,
}

/// The pyramid from the camera through a tile's four corner rays.
struct Pyramid {
    origin: Point3<f64>,
    /// Inward normals of its four sides.
    planes: [Vector3<f64>; 4],
}

impl Pyramid {
    fn new(origin: Point3<f64>, corners: [Vector3<f64>; 4]) -> Self {
        let centre: Vector3<f64> = corners.iter().sum();
        let planes = std::array::from_fn(|i| {
            let n = corners[i].cross(&corners[(i + 1) % 4]);
            if n.dot(&centre) < 0.0 { -n } else { n }
        });
        Self { origin, planes }
    }

    /// Whether the box lies wholly outside one side (conservatively).
    fn misses(&self, mins: &Point3<f64>, maxs: &Point3<f64>) -> bool {
        self.planes.iter().any(|n| {
            // The box's corner farthest along the normal.
            let v = Vector3::new(
                if n.x > 0.0 { maxs.x } else { mins.x },
                if n.y > 0.0 { maxs.y } else { mins.y },
                if n.z > 0.0 { maxs.z } else { mins.z },
            ) - self.origin.coords;
            n.dot(&v) < -SLACK * n.norm() * (1.0 + v.norm())
        })
    }

    /// Distance from the camera to the box (0 inside).
    fn distance(&self, mins: &Point3<f64>, maxs: &Point3<f64>) -> f64 {
        let o = self.origin;
        (Point3::new(o.x.clamp(mins.x, maxs.x), o.y.clamp(mins.y, maxs.y), o.z.clamp(mins.z, maxs.z)) - o).norm()
    }
}

impl TileRays {
    /// Collects the primitives whose boxes meet the pyramid spanned by the
    /// four corner rays `corners` (in order round the tile, map frame)
    /// within `max_toi` of `origin`.
    pub fn collect(&mut self, world: &World, origin: Point3<f64>, corners: [Vector3<f64>; 4], max_toi: f64) {
        self.origin = origin;
        self.max_toi = max_toi;
        self.candidates.clear();
        let pyramid = Pyramid::new(origin, corners);
        let candidates = &mut self.candidates;
        world.bvh().traverse(|node| {
            let (mins, maxs) = (node.mins(), node.maxs());
            let d = pyramid.distance(&mins, &maxs);
            if d > max_toi + SLACK || pyramid.misses(&mins, &maxs) {
                return TraversalAction::Prune;
            }
            if let Some(i) = node.leaf_data() {
                candidates.push((d, i));
            }
            TraversalAction::Continue
        });
        self.candidates.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    }

    /// First hit of the ray along unit `dir` (one of the tile's rays), the
    /// ground included.
    pub fn cast(&self, world: &World, dir: &Vector3<f64>) -> Option<RayHit> {
        let ground = World::ground_hit(&self.origin, dir, self.max_toi);
        let limit = ground.map_or(self.max_toi, |h| h.toi);
        let ray = Ray::new(self.origin, *dir);
        let inv_dir = dir.map(|v| 1.0 / v);
        let aabbs = world.aabbs();
        let mut nearest: Option<RayHit> = None;
        let mut bound = limit;
        for &(d, i) in &self.candidates {
            if d > bound + SLACK {
                break;
            }
            let b = &aabbs[i as usize];
            if slab(&self.origin, &inv_dir, &b.mins, &b.maxs, bound + SLACK) > bound + SLACK {
                continue;
            }
            let i = i as usize;
            let Some((toi, normal)) = world.cast_primitive(i, &ray, bound) else { continue };
            let closer = nearest.is_none_or(|n| n.beaten_by(toi, i));
            if toi < limit && closer {
                nearest = Some(RayHit { toi, normal, primitive: Some(i) });
                bound = toi;
            }
        }
        nearest.or(ground)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use plantnav::camera::{PinholeIntrinsics, optical_pose};
    use proptest::prelude::*;

    fn world() -> &'static World {
        static WORLD: std::sync::OnceLock<World> = std::sync::OnceLock::new();
        WORLD.get_or_init(|| {
            let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../sim_scenarios/row_end_touch.toml");
            Scenario::load(file.as_ref()).unwrap().world.build().unwrap()
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

        /// Every ray of every tile hits what the BVH walk per ray hits:
        /// same primitive, same distance, same normal; cameras among the
        /// plants too (inside leaves, where ties at distance 0 are many).
        #[test]
        fn a_tile_of_rays_hits_what_each_ray_alone_hits(
            x in 4.0f64..8.0, y in -2.5f64..1.5, z in 0.05f64..1.2, yaw in -3.2f64..3.2, pitch in -0.6f64..0.9,
            max_toi in 0.5f64..8.0,
        ) {
            let world = world();
            let k = PinholeIntrinsics::from_fov(1.5, 40, 30).unwrap();
            let t = optical_pose(Point3::new(x, y, z), yaw, pitch);
            let origin = Point3::from(t.translation.vector);
            let dir = |c: u32, r: u32| (t.rotation * k.back_project_pixel(c, r, 1.0).coords).normalize();
            let mut tile = TileRays::default();
            for (c0, r0) in [(0, 0), (16, 0), (32, 16), (8, 22)] {
                let (c1, r1) = ((c0 + 7).min(39), (r0 + 7).min(29));
                tile.collect(world, origin, [(c0, r0), (c1, r0), (c1, r1), (c0, r1)].map(|(c, r)| dir(c, r)), max_toi);
                for r in r0..=r1 {
                    for c in c0..=c1 {
                        let d = dir(c, r);
                        let want = world.cast_ray(&origin, &d, max_toi);
                        let got = tile.cast(world, &d);
                        prop_assert_eq!(got.map(|h| (h.toi, h.primitive, h.normal)), want.map(|h| (h.toi, h.primitive, h.normal)), "pixel ({}, {})", c, r);
                    }
                }
            }
        }
    }
}
