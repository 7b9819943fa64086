//! Fusing one frame: hits, free-space clearing, semantic updates.
//!
//! Like OctoMap's `insertPointCloud`, a frame updates each voxel at most
//! once. All depth pixels that land in one voxel in one frame are averaged
//! into one observation before the Bayesian update, because neighbouring
//! pixels of one image are not independent evidence. Which voxels a frame
//! clears is decided in [`super::clearing`].

use nalgebra::Point3;
use rustc_hash::FxHashMap;

use super::clearing::{ClearingMethod, FrameRays, missed_by_projection, missed_by_walk};
use super::voxel::{MapStamp, Voxel};
use super::{VoxelKey, VoxelMap, VoxelMapError};
use crate::frame::{Frame, NUM_CLASSES};

/// What one call to [`VoxelMap::integrate`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IntegrationStats {
    /// Valid depth pixels within range that inserted a hit.
    pub points_inserted: usize,
    /// Rays traced for clearing (in-range hits plus returns beyond max_range).
    pub rays_cast: usize,
    /// Distinct voxels hit.
    pub voxels_hit: usize,
    /// Existing voxels that a ray passed through (through their core).
    pub voxels_missed: usize,
    /// Voxels dropped because they fell below the free threshold.
    pub voxels_removed: usize,
}

/// The observations of one frame that fell into one voxel, summed.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct HitSum {
    pub(super) probs: [f32; NUM_CLASSES],
    pub(super) traversability: f32,
    /// Returns with class evidence.
    pub(super) count: u32,
    /// Returns of a detected person (no class evidence).
    pub(super) people: u32,
}

impl HitSum {
    fn add(&mut self, other: &HitSum) {
        for (a, b) in self.probs.iter_mut().zip(other.probs) {
            *a += b;
        }
        self.traversability += other.traversability;
        self.count += other.count;
        self.people += other.people;
    }
}

/// Buffers reused from frame to frame so integration does not allocate.
#[derive(Debug, Clone, Default)]
pub(super) struct Scratch {
    hits: FxHashMap<u64, HitSum>,
    ends: Vec<([f64; 3], bool)>,
    t_end: Vec<f32>,
    candidates: Vec<VoxelKey>,
    missed: Vec<VoxelKey>,
    bits: Vec<u64>,
    block_bits: Vec<u64>,
    edges: Vec<bool>,
    /// Per pixel, the nearest valid depth within the edge margin and one
    /// pixel (infinite where none): how far an edge pixel's ray is free.
    nearest: Vec<f32>,
    nearest_rows: Vec<f32>,
    tile_max: Vec<f32>,
}

/// Marks in `out` the pixels within `margin` (Chebyshev) of a depth edge:
/// two valid 4-neighbours whose inverse depths differ by more than
/// `threshold` (1/m). Inverse depth, because on a plane it is affine in the
/// pixel coordinates: a floor seen at a grazing angle changes smoothly in
/// it (about 0.01 m⁻¹ a pixel at 320 × 240) where depth itself jumps.
pub(super) fn depth_edges(depth: &crate::camera::DepthImage, threshold: f64, margin: u32, out: &mut Vec<bool>) {
    let (w, h) = (depth.width() as usize, depth.height() as usize);
    out.clear();
    out.resize(w * h, false);
    if threshold <= 0.0 {
        return;
    }
    let d = depth.data();
    let valid = |i: usize| crate::camera::is_valid_depth(d[i]);
    let jump = |a: usize, b: usize| valid(a) && valid(b) && f64::from((1.0 / d[a] - 1.0 / d[b]).abs()) > threshold;
    let mut edge = vec![false; w * h];
    for r in 0..h {
        for c in 0..w {
            let i = r * w + c;
            if c + 1 < w && jump(i, i + 1) {
                edge[i] = true;
                edge[i + 1] = true;
            }
            if r + 1 < h && jump(i, i + w) {
                edge[i] = true;
                edge[i + w] = true;
            }
        }
    }
    // Dilate by `margin`: rows, then columns (a square neighbourhood).
    let m = margin as usize;
    let mut rows = vec![false; w * h];
    for r in 0..h {
        for c in 0..w {
            if edge[r * w + c] {
                for cc in c.saturating_sub(m)..=(c + m).min(w - 1) {
                    rows[r * w + cc] = true;
                }
            }
        }
    }
    for r in 0..h {
        for c in 0..w {
            if rows[r * w + c] {
                for rr in r.saturating_sub(m)..=(r + m).min(h - 1) {
                    out[rr * w + c] = true;
                }
            }
        }
    }
}

/// Per pixel, the smallest valid depth within `radius` pixels (a square
/// window; infinite where there is none), into `out`; `rows` is scratch.
fn nearest_depth(depth: &crate::camera::DepthImage, radius: u32, rows: &mut Vec<f32>, out: &mut Vec<f32>) {
    let (w, h) = (depth.width() as usize, depth.height() as usize);
    let r = radius as usize;
    let d = depth.data();
    let valid = |v: f32| if crate::camera::is_valid_depth(v) { v } else { f32::INFINITY };
    // Separable: along rows, then along columns.
    rows.clear();
    rows.extend((0..h).flat_map(|y| {
        (0..w).map(move |x| {
            d[y * w + x.saturating_sub(r)..=y * w + (x + r).min(w - 1)]
                .iter()
                .fold(f32::INFINITY, |m, v| m.min(valid(*v)))
        })
    }));
    out.clear();
    out.extend((0..h).flat_map(|y| {
        let rows = &rows;
        (0..w).map(move |x| {
            (y.saturating_sub(r)..=(y + r).min(h - 1)).map(|yy| rows[yy * w + x]).fold(f32::INFINITY, f32::min)
        })
    }));
}

/// Grows the box `lo..=hi` to hold `k`.
fn widen(lo: &mut VoxelKey, hi: &mut VoxelKey, k: VoxelKey) {
    *lo = VoxelKey::new(lo.x.min(k.x), lo.y.min(k.y), lo.z.min(k.z));
    *hi = VoxelKey::new(hi.x.max(k.x), hi.y.max(k.y), hi.z.max(k.z));
}

/// Half-width of the window that must hold no return at all before a
/// pixel's ray clears (`no_return_clearing`), pixels: a dropout on a
/// surface that returns elsewhere is a hole, not open space.
const NO_RETURN_WINDOW: u32 = 2;

/// A detected person's returns are forgotten this long after the person
/// was last seen there, seconds, once the camera looks at where they were
/// and does not see them: behind leaves, no ray can clear or update such a
/// voxel, and a person who is still there is seen again. A person stands
/// on the floor, so the camera looks at where they were when it sees the
/// voxel or any part of the column beneath it: close up, the head and arms
/// of someone who left lie above the view, while anyone still standing
/// there is seen in that column again. Out of view it stays: a bystander
/// the robot turned away from is still standing there. A voxel nothing
/// else returned from is dropped; one with other returns keeps them and is
/// what they say (the leaves the person stood in, a box they leant on, the
/// fringe of the person where the detector's mask fell short of the body).
const PERSON_DECAY_S: f64 = 3.0;

/// How far from where a person is seen now their unseen voxels stay, metres:
/// a torso or an outstretched arm overhangs the legs the camera sees, so
/// a look at the empty floor beneath it is no look at where they are.
const PERSON_REACH_M: f64 = 0.7;

/// Frames with a smaller share of pixels with a return clear nothing by
/// `no_return_clearing` and forget no person: the sensor is blind
/// (something right in front of the lens), it did not look.
const MIN_RETURN_SHARE: f64 = 0.5;

/// Whether the ray through camera point `p_c` meets the floor (z = 0)
/// within `far` of the camera: there a missing return means something
/// hides the floor (too near to measure, or absorbing), not open space.
fn meets_floor(t: &nalgebra::Isometry3<f64>, p_c: &Point3<f64>, far: f64) -> bool {
    let dir = t.rotation * p_c.coords.normalize();
    let height = t.translation.vector.z;
    dir.z < 0.0 && height / -dir.z < far
}

fn no_return_around(depth: &crate::camera::DepthImage, col: u32, row: u32) -> bool {
    let (w, h) = (depth.width(), depth.height());
    let rows = row.saturating_sub(NO_RETURN_WINDOW)..=(row + NO_RETURN_WINDOW).min(h - 1);
    rows.into_iter().all(|r| {
        let cols = col.saturating_sub(NO_RETURN_WINDOW)..=(col + NO_RETURN_WINDOW).min(w - 1);
        cols.into_iter().all(|c| depth.get(c, r).is_none())
    })
}

/// The candidates whose core some ray of `rays` passes through, by `method`, appended to `missed`.
fn find_missed(
    method: ClearingMethod,
    rays: &FrameRays<'_>,
    span: (VoxelKey, VoxelKey),
    candidates: &[VoxelKey],
    tile_max: &mut Vec<f32>,
    bits: (&mut Vec<u64>, &mut Vec<u64>),
    missed: &mut Vec<VoxelKey>,
) {
    match method {
        ClearingMethod::Projective => missed_by_projection(rays, candidates, tile_max, missed),
        ClearingMethod::RayWalk => missed_by_walk(rays, span, candidates, bits, missed),
    }
}

impl VoxelMap {
    /// Forgets the person in the voxels whose person was last seen more
    /// than [`PERSON_DECAY_S`] before `now`, whose column (the voxel or any
    /// below it down to the floor, z = 0) lies in this frame's view (`k`,
    /// `t_map_camera`, within `max_range`; only frames that are not blind,
    /// see [`MIN_RETURN_SHARE`]), and within [`PERSON_REACH_M`]
    /// of which no person was seen since; returns how many voxels that
    /// dropped (those only a person ever returned from).
    fn forget_people(
        &mut self,
        now: MapStamp,
        k: &crate::camera::PinholeIntrinsics,
        t_map_camera: &nalgebra::Isometry3<f64>,
    ) -> usize {
        let (voxels, dirty) = (&mut self.voxels, &mut self.dirty_columns);
        let before = voxels.len();
        let decay_ms = PERSON_DECAY_S * 1000.0;
        let (s, max_range) = (self.config.voxel_size, self.config.max_range);
        let t_camera_map = t_map_camera.inverse();
        let in_view = |key: VoxelKey| {
            let p = t_camera_map * key.centre(s);
            p.coords.norm() <= max_range && k.project(&p).is_some()
        };
        let column_in_view = |key: VoxelKey| (key.z.min(0)..=key.z).any(|z| in_view(VoxelKey::new(key.x, key.y, z)));
        let recent = |v: &Voxel| v.person_seen().is_some_and(|t| f64::from(now.0) - f64::from(t.0) <= decay_ms);
        // Where a person is now: the columns seen holding one lately.
        let mut present: Vec<(i32, i32)> = self
            .person_voxels
            .iter()
            .map(|&packed| VoxelKey::unpack(packed))
            .filter(|&key| voxels.get(key).is_some_and(recent))
            .map(|key| key.column())
            .collect();
        present.sort_unstable();
        present.dedup();
        let reach = PERSON_REACH_M / s;
        let near_someone =
            |key: VoxelKey| present.iter().any(|&(x, y)| f64::from(x - key.x).hypot(f64::from(y - key.y)) <= reach);
        self.person_voxels.retain(|&packed| {
            let key = VoxelKey::unpack(packed);
            let Some(v) = voxels.get_mut(key) else { return false };
            if v.person_seen().is_none() {
                return false;
            }
            if recent(v) || !column_in_view(key) || near_someone(key) {
                return true;
            }
            // A voxel a person gave at least half its returns (their fringe,
            // where the mask falls short of the body) keeps the rest too:
            // dropping those freed a bystander's cell in campaign bay
            // 00398, whose legs the leaves hid while their column was in
            // view.
            if v.only_person() && !v.contact() {
                voxels.remove(key);
            } else {
                v.forget_person();
            }
            dirty.insert(key.column());
            false
        });
        before - voxels.len()
    }

    /// Fuses one frame into the map.
    ///
    /// For every valid depth pixel at range `r` (Euclidean, from the camera):
    /// `r < min_range` is ignored; `r ≤ max_range` inserts a hit in its voxel
    /// and clears the voxels on the ray before it; beyond `max_range` only
    /// clears. Clearing never reaches past `max_ray_length`. Hit voxels get
    /// `L_occ += logit(prob_hit)`, the class and traversability updates with
    /// the frame's averaged observation; missed voxels `L_occ +=
    /// logit(prob_miss)`, and are dropped below `free_threshold`.
    pub fn integrate(&mut self, frame: &Frame) -> Result<IntegrationStats, VoxelMapError> {
        let stride = frame.validate()?;
        let stamp = self.observation_stamp(frame.stamp)?;
        let cfg = self.config;
        let s = cfg.voxel_size;
        let t = frame.t_map_camera;
        let origin = Point3::from(t.translation.vector);
        // Everything a ray can reach lies within max_ray_length of the origin:
        // check that box once instead of every point.
        let reach = nalgebra::Vector3::repeat(cfg.max_ray_length.max(cfg.max_range) + s);
        self.key_of(&(origin - reach))?;
        self.key_of(&(origin + reach))?;

        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.hits.clear();
        scratch.ends.clear();
        scratch.t_end.clear();
        let mut stats = IntegrationStats::default();
        // `floor` is a library call on baseline x86-64; the reach check
        // above keeps every value here well inside i32.
        let floor = |v: f64| {
            let i = v as i32;
            i - i32::from(f64::from(i) > v)
        };
        let key_of = |p: [f64; 3]| VoxelKey::new(floor(p[0]), floor(p[1]), floor(p[2]));
        let mut pending: Option<(u64, HitSum)> = None;
        let o = [origin.x / s, origin.y / s, origin.z / s];
        let (mut lo, mut hi) = (key_of(o), key_of(o));

        let k = &frame.intrinsics;
        depth_edges(&frame.depth, cfg.depth_edge_threshold, cfg.depth_edge_margin, &mut scratch.edges);
        if cfg.depth_edge_threshold > 0.0 {
            nearest_depth(&frame.depth, cfg.depth_edge_margin + 1, &mut scratch.nearest_rows, &mut scratch.nearest);
        }
        let [near, far] = cfg.no_return_clearing;
        // A frame mostly without returns is a sensor that sees nothing
        // (something right in front of the lens), not open space.
        let returns = frame.depth.data().iter().filter(|v| crate::camera::is_valid_depth(**v)).count();
        let blind = (returns as f64) < MIN_RETURN_SHARE * frame.depth.data().len() as f64;
        let (near, far) = if blind { (0.0, 0.0) } else { (near, far) };
        // Rays of pixels without a return (see `no_return_clearing`), apart from the others.
        let (mut nr_t_end, mut nr_ends) = (Vec::new(), Vec::new());
        for row in 0..k.height {
            for col in 0..k.width {
                scratch.t_end.push(f32::NAN);
                if far > near {
                    nr_t_end.push(f32::NAN);
                }
                if scratch.edges[(row * k.width + col) as usize] {
                    // An edge pixel's depth may be a flying pixel between
                    // the surfaces around it, but its ray is free up to the
                    // nearest of them: it clears that far, a voxel short,
                    // and inserts nothing. One without a return of its own
                    // clears nothing: what it missed may be nearer (black,
                    // or too close).
                    let Some(own) = frame.depth.get(col, row) else { continue };
                    let z = own.min(f64::from(scratch.nearest[(row * k.width + col) as usize])) - s;
                    let p_c = k.back_project_pixel(col, row, z.max(0.0));
                    if z.is_finite() && p_c.coords.norm() >= cfg.min_range {
                        let z = z.min(cfg.max_ray_length / p_c.coords.norm() * z);
                        let end = t * k.back_project_pixel(col, row, z);
                        let e = [end.x / s, end.y / s, end.z / s];
                        widen(&mut lo, &mut hi, key_of(e));
                        *scratch.t_end.last_mut().expect("pushed above") = z as f32;
                        scratch.ends.push((e, true));
                    }
                    continue;
                }
                let Some(z) = frame.depth.get(col, row) else {
                    let p_c = k.back_project_pixel(col, row, 1.0);
                    if far > near && no_return_around(&frame.depth, col, row) && !meets_floor(&t, &p_c, far) {
                        let z = far / p_c.coords.norm();
                        let end = t * k.back_project_pixel(col, row, z);
                        let e = [end.x / s, end.y / s, end.z / s];
                        widen(&mut lo, &mut hi, key_of(e));
                        *nr_t_end.last_mut().expect("pushed above") = z as f32;
                        nr_ends.push((e, true));
                    }
                    continue;
                };
                let p_c = k.back_project_pixel(col, row, z);
                let range = p_c.coords.norm();
                if range < cfg.min_range {
                    continue;
                }
                let p_m = t * p_c;
                let hit = range <= cfg.max_range;
                if hit {
                    let packed = key_of([p_m.x / s, p_m.y / s, p_m.z / s]).pack();
                    // Neighbouring pixels mostly land in the same voxel: sum
                    // them apart and hash once a run.
                    let e = match &mut pending {
                        Some((k, e)) if *k == packed => e,
                        _ => {
                            if let Some((k, e)) = pending.take() {
                                scratch.hits.entry(k).or_default().add(&e);
                            }
                            &mut pending.insert((packed, HitSum::default())).1
                        }
                    };
                    if frame.is_person((row * k.width + col) as usize) {
                        e.people += 1;
                    } else {
                        let probs = frame.semantics.class_probs(col / stride, row / stride);
                        for (a, b) in e.probs.iter_mut().zip(probs) {
                            *a += b;
                        }
                        e.traversability += frame.semantics.traversability(col / stride, row / stride);
                        e.count += 1;
                    }
                    stats.points_inserted += 1;
                }
                // The clearing segment, truncated at max_ray_length.
                let (end, t_end, include_end) = if range > cfg.max_ray_length {
                    let f = cfg.max_ray_length / range;
                    (origin + (p_m - origin) * f, z * f, true)
                } else {
                    (p_m, z, !hit)
                };
                let e = [end.x / s, end.y / s, end.z / s];
                widen(&mut lo, &mut hi, key_of(e));
                *scratch.t_end.last_mut().expect("pushed above") = t_end as f32;
                scratch.ends.push((e, include_end));
            }
        }
        if let Some((k, e)) = pending.take() {
            scratch.hits.entry(k).or_default().add(&e);
        }
        stats.rays_cast = scratch.ends.len();

        // Existing voxels the rays could reach that this frame did not hit:
        // only the blocks of the rays' box are visited, whatever the map holds.
        scratch.candidates.clear();
        let (hits, candidates) = (&scratch.hits, &mut scratch.candidates);
        self.voxels.for_each_in_box(lo, hi, |k| {
            if !hits.contains_key(&k.pack()) {
                candidates.push(k);
            }
        });
        scratch.missed.clear();
        if !scratch.ends.is_empty() && !scratch.candidates.is_empty() {
            let rays = FrameRays {
                intrinsics: k,
                t_map_camera: &t,
                t_end: &scratch.t_end,
                ends: &scratch.ends,
                voxel_size: s,
                core: cfg.clearing_core,
            };
            let bits = (&mut scratch.bits, &mut scratch.block_bits);
            find_missed(
                cfg.clearing,
                &rays,
                (lo, hi),
                &scratch.candidates,
                &mut scratch.tile_max,
                bits,
                &mut scratch.missed,
            );
        }
        if !nr_ends.is_empty() {
            // Only voxels wholly beyond `near` (and not cleared already) are candidates.
            let mut cleared = scratch.missed.clone();
            cleared.sort_unstable_by_key(|k| k.pack());
            let beyond = |key: &VoxelKey| {
                let c = self.centre_of(*key);
                let known = cleared.binary_search_by_key(&key.pack(), |k| k.pack()).is_ok();
                (c - origin).norm() - s * 0.87 >= near && !known
            };
            let candidates: Vec<VoxelKey> = scratch.candidates.iter().copied().filter(beyond).collect();
            let rays = FrameRays {
                intrinsics: k,
                t_map_camera: &t,
                t_end: &nr_t_end,
                ends: &nr_ends,
                voxel_size: s,
                core: cfg.clearing_core,
            };
            let bits = (&mut scratch.bits, &mut scratch.block_bits);
            find_missed(cfg.clearing, &rays, (lo, hi), &candidates, &mut scratch.tile_max, bits, &mut scratch.missed);
        }

        let free_l = super::logit(cfg.sensor.free_threshold) as f32;
        for &key in &scratch.missed {
            let v = self.voxels.get_mut(key).expect("candidates come from the map");
            // What the body met stays, whatever the camera sees there
            // (glass, a thin wire, something black).
            if v.contact() {
                continue;
            }
            v.fuse_occupancy(false, &cfg.sensor);
            v.set_last_update(stamp);
            stats.voxels_missed += 1;
            if v.occupancy_log_odds() < free_l {
                self.voxels.remove(key);
                stats.voxels_removed += 1;
            }
            self.dirty_columns.insert(key.column());
        }

        for (&packed, h) in &scratch.hits {
            let key = VoxelKey::unpack(packed);
            let (v, _) = self.voxels.get_or_insert_with(key, || Voxel::unobserved(stamp));
            v.fuse_occupancy(true, &cfg.sensor);
            if h.count > 0 {
                let n = h.count as f32;
                v.fuse_class(&h.probs.map(|p| p / n), &cfg.sensor);
                v.fuse_traversability(f64::from(h.traversability / n), &cfg.sensor);
            }
            v.add_hits(h.count, h.people, stamp);
            if h.people > 0 {
                self.person_voxels.insert(packed);
            }
            v.set_last_update(stamp);
            self.dirty_columns.insert(key.column());
        }
        stats.voxels_hit = scratch.hits.len();
        // A blind frame is no look at where a person was either: a robot
        // that pushes its camera into leaves beside a bystander must not
        // forget them (campaign bay 00056, backing up into the foliage).
        if !blind {
            stats.voxels_removed += self.forget_people(stamp, k, &t);
        }
        self.scratch = scratch;
        Ok(stats)
    }
}

#[cfg(test)]
mod tests {
    use super::{depth_edges, meets_floor};
    use crate::camera::{DepthImage, optical_pose};
    use nalgebra::Point3;

    #[test]
    fn rays_below_the_horizon_meet_the_floor() {
        // A camera 0.6 m up, pitched 20 degrees down: its centre ray meets
        // the floor 1.75 m away; a ray 30 degrees higher never does.
        let t = optical_pose(Point3::new(0.0, 0.0, 0.6), 0.0, 20f64.to_radians());
        let centre = Point3::new(0.0, 0.0, 1.0);
        assert!(meets_floor(&t, &centre, 4.0));
        assert!(!meets_floor(&t, &centre, 1.5), "beyond far");
        let up = Point3::new(0.0, -(30f64.to_radians()).tan(), 1.0);
        assert!(!meets_floor(&t, &up, 4.0));
    }

    #[test]
    fn a_step_is_an_edge_and_a_slope_is_not() {
        // Left half at 1 m, right half at 2 m: a jump of 0.5 m⁻¹.
        let step = DepthImage::new(20, 4, (0..80).map(|i| if i % 20 < 10 { 1.0 } else { 2.0 }).collect()).unwrap();
        let mut out = Vec::new();
        depth_edges(&step, 0.03, 2, &mut out);
        for r in 0..4 {
            let row: Vec<bool> = out[r * 20..(r + 1) * 20].to_vec();
            assert_eq!(row.iter().filter(|&&e| e).count(), 6, "row {r}: {row:?}");
            assert!(row[7] && row[12] && !row[6] && !row[13]);
        }
        // A floor seen at a grazing angle: depth grows fast, inverse depth evenly.
        let slope = DepthImage::new(4, 40, (0..160).map(|i| 1.0 / (1.0 - 0.02 * (i / 4) as f32)).collect()).unwrap();
        depth_edges(&slope, 0.03, 2, &mut out);
        assert!(out.iter().all(|e| !e));
        depth_edges(&step, 0.0, 2, &mut out);
        assert!(out.iter().all(|e| !e), "threshold 0 disables");
    }
}
