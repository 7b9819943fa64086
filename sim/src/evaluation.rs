//! The evaluation set of the seed paper's comparison (issue 6): held-out
//! test frames of row ends where the unfamiliar variety (flowering) spills
//! into the cross aisle beside pots, boxes and shelves, and support
//! (image, interaction mask) pairs from simulated touches. Deterministic by
//! seed.
//!
//! A support pair is made the way the robot makes one: a person's hand
//! rests on a flowering plant part, the robot (stopped) takes
//! `touch_frames` noisy RGB-D frames, fuses their depth into a
//! [`VoxelMap`], lifts the detected hand keypoint with [`mark_touch`] and
//! ORs the frames' [`interaction_mask`]s. Its *noisy* mask carries what a
//! real one does: depth noise, a colour–depth registration offset of a few
//! pixels, pose jitter and keypoint noise, so it spills onto the hand, the
//! ground and whatever stands behind the plant. Its *clean* mask is the
//! same mask restricted to ground-truth plant pixels: the touched region
//! without the spill, as a perfect sensor would give it.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::appearance::Variety;
use crate::render::{CameraRig, Lighting, Renderer, SensorNoise};
use crate::world::{GroundKind, ObjectSpec, RowSpec, World, WorldSpec, person_shapes};
use plantnav::camera::{DepthImage, PinholeIntrinsics, optical_pose};
use plantnav::frame::{Frame, SemanticClass, SemanticImage};
use plantnav::touch::{EarlierView, HandKeypoint, TouchConfig, interaction_mask, mark_touch, without_foreground};
use plantnav::voxel_map::{VoxelMap, VoxelMapConfig};

/// How the evaluation set is made.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalSetConfig {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Held-out test frames.
    pub test_frames: usize,
    /// Support (image, mask) pairs, one touch each.
    pub support_pairs: usize,
    /// Collateral frames: a row end overgrown by the unfamiliar variety
    /// with one of every kind of real obstacle beside it (a box, a shelf,
    /// a pot, a pipe, a person), to see which kinds a new row claims.
    pub collateral_frames: usize,
    /// Frames per touch whose interaction masks are OR-ed.
    pub touch_frames: usize,
    /// Seed (the training set uses 1, the model card's held-out set 2).
    pub seed: u64,
    /// Sensor noise of every frame; the registration offset is drawn per
    /// touch (see `registration_px`) and replaces the one given here.
    pub noise: SensorNoise,
    /// Largest colour–depth registration offset per axis, pixels.
    pub registration_px: i32,
    /// Pose jitter of the robot's estimate per frame: σ of the position, metres.
    pub pose_sigma_m: f64,
    /// Pose jitter per frame: σ of each rotation angle, degrees.
    pub pose_sigma_deg: f64,
    /// σ of the hand detector's keypoint, pixels.
    pub keypoint_sigma_px: f64,
    /// Lifting and marking the touch (radius 5 cm by default).
    pub touch: TouchConfig,
}

impl Default for EvalSetConfig {
    fn default() -> Self {
        Self {
            width: 320,
            height: 240,
            hfov_deg: 87.0,
            test_frames: 15,
            support_pairs: 5,
            collateral_frames: 10,
            touch_frames: 5,
            seed: 3,
            noise: SensorNoise { depth_sigma_at_1m: 0.005, ..SensorNoise::default() },
            registration_px: 3,
            pose_sigma_m: 0.005,
            pose_sigma_deg: 0.3,
            keypoint_sigma_px: 2.0,
            touch: TouchConfig::default(),
        }
    }
}

/// A held-out test frame.
#[derive(Debug, Clone)]
pub struct TestFrame {
    /// Colour, row-major.
    pub rgb: Vec<[u8; 3]>,
    /// Ground-truth class per pixel (`SemanticClass as u8`, 255 = nothing).
    pub labels: Vec<u8>,
    /// Ground-truth part per pixel (index into [`Part::ALL`], 255 = ground or nothing).
    pub part: Vec<u8>,
}

/// A support pair: the last touch frame and its masks.
#[derive(Debug, Clone)]
pub struct SupportPair {
    /// Colour of the last touch frame.
    pub rgb: Vec<[u8; 3]>,
    /// Its ground-truth classes (for mask statistics only).
    pub labels: Vec<u8>,
    /// The OR-ed interaction mask as the robot builds it from noisy frames.
    pub noisy_mask: Vec<bool>,
    /// The noisy mask restricted to ground-truth plant pixels.
    pub clean_mask: Vec<bool>,
    /// Registration offset of this touch's frames, pixels.
    pub registration_offset: [i32; 2],
}

/// The whole set.
#[derive(Debug, Clone)]
pub struct EvalSet {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Test frames.
    pub test: Vec<TestFrame>,
    /// Support pairs.
    pub support: Vec<SupportPair>,
    /// Collateral frames (every kind of real obstacle in view).
    pub collateral: Vec<TestFrame>,
}

/// Share of a mask's pixels that ground truth calls plant, and its size.
pub fn mask_plant_share(mask: &[bool], labels: &[u8]) -> (f64, usize) {
    let n = mask.iter().filter(|m| **m).count();
    let plant = mask.iter().zip(labels).filter(|(m, l)| **m && **l == SemanticClass::Plant as u8).count();
    (if n == 0 { 0.0 } else { plant as f64 / n as f64 }, n)
}

fn invalid(field: &str, message: String) -> SimError {
    SimError::Invalid { field: field.into(), message }
}

/// A row-end scene: 2–4 rows of familiar varieties whose ends are
/// overgrown, some by the flowering variety, man-made objects beside the
/// row ends, and a camera in the cross aisle looking at them.
fn row_end_scene(rng: &mut ChaCha8Rng, k: PinholeIntrinsics) -> (WorldSpec, CameraRig, Lighting) {
    let familiar = [Variety::Common, Variety::Common, Variety::Yellowing, Variety::Shadow];
    let spacing = rng.random_range(1.3..1.8);
    let n_rows = rng.random_range(2..=4);
    let length = rng.random_range(3.0..6.0);
    let mut rows = Vec::new();
    let mut ys = Vec::new();
    // About half the row ends are overgrown by the unfamiliar variety, at
    // least one; the others by the row's own.
    let unfamiliar_row = rng.random_range(0..n_rows);
    for r in 0..n_rows {
        let y = (f64::from(r) - f64::from(n_rows - 1) / 2.0) * spacing;
        ys.push(y);
        let variety = familiar[rng.random_range(0..familiar.len())];
        let unfamiliar = r == unfamiliar_row || rng.random::<bool>();
        rows.push(RowSpec {
            from: [0.0, y],
            to: [length, y],
            spacing: rng.random_range(0.4..0.6),
            height: rng.random_range(0.8..1.3),
            leaf_reach: rng.random_range(0.3..0.55),
            variety,
            end_overgrowth: rng.random_range(0.5..1.1),
            end_variety: Some(if unfamiliar { Variety::Flowering } else { variety }),
        });
    }
    // Objects beside the row ends, in the gaps between rows, where a wrong
    // "plant" would let the robot drive into them.
    let mut objects = Vec::new();
    for _ in 0..rng.random_range(1..=3) {
        let gap = rng.random_range(0..n_rows - 1) as usize;
        let at = [length + rng.random_range(0.1..0.9), (ys[gap] + ys[gap + 1]) / 2.0 + rng.random_range(-0.25..0.25)];
        objects.push(match rng.random_range(0..3) {
            0 => ObjectSpec::Box {
                at,
                size: [rng.random_range(0.3..0.6), rng.random_range(0.3..0.6), rng.random_range(0.3..0.8)],
                yaw_deg: rng.random_range(0.0..90.0),
            },
            1 => ObjectSpec::Shelf { at, size: [0.6, 0.4, 1.0], yaw_deg: rng.random_range(0.0..90.0) },
            _ => ObjectSpec::Pot { at },
        });
    }
    let world = WorldSpec {
        seed: rng.random(),
        ground: if rng.random::<bool>() { GroundKind::Concrete } else { GroundKind::Soil },
        rows,
        objects,
    };
    let camera = Point3::new(
        length + rng.random_range(2.0..2.8),
        rng.random_range(ys[0]..=ys[ys.len() - 1]),
        rng.random_range(0.5..0.85),
    );
    let yaw = std::f64::consts::PI + rng.random_range(-0.45..0.45);
    let rig = CameraRig { intrinsics: k, t_map_camera: optical_pose(camera, yaw, rng.random_range(0.15..0.4)) };
    let lighting = Lighting {
        sun_direction: [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.3..1.0)],
        sun: rng.random_range(0.55..0.85),
        ambient: rng.random_range(0.25..0.4),
        ..Lighting::default()
    };
    (world, rig, lighting)
}

/// A voxel map holding the geometry of `frames` (the touch marks only
/// observed voxels; the semantics do not matter for the masks).
fn fused(frames: &[(DepthImage, Isometry3<f64>)], k: &PinholeIntrinsics) -> Result<VoxelMap, SimError> {
    let err = |e: &dyn std::fmt::Display| invalid("voxel_map", e.to_string());
    let mut map = VoxelMap::new(VoxelMapConfig::default()).map_err(|e| err(&e))?;
    for (i, (depth, pose)) in frames.iter().enumerate() {
        let semantics =
            SemanticImage::uniform(k.width / 4, k.height / 4, SemanticClass::Ground, 0.5, 0.5).map_err(|e| err(&e))?;
        let frame = Frame {
            depth: depth.clone(),
            intrinsics: *k,
            t_map_camera: *pose,
            semantics,
            stamp: i as f64,
            people: None,
        };
        map.integrate(&frame).map_err(|e| err(&e))?;
    }
    Ok(map)
}

impl EvalSetConfig {
    /// Checks the sizes and counts.
    pub fn validate(&self) -> Result<(), SimError> {
        if self.width < 8 || self.height < 8 || !self.width.is_multiple_of(8) || !self.height.is_multiple_of(8) {
            return Err(invalid("width/height", format!("{}x{} must be multiples of 8", self.width, self.height)));
        }
        if self.test_frames == 0 || self.support_pairs == 0 || self.touch_frames == 0 {
            return Err(invalid("test_frames/support_pairs/touch_frames", "must be >= 1".into()));
        }
        for (f, v) in [
            ("pose_sigma_m", self.pose_sigma_m),
            ("pose_sigma_deg", self.pose_sigma_deg),
            ("keypoint_sigma_px", self.keypoint_sigma_px),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(f, format!("{v} must be >= 0")));
            }
        }
        if self.registration_px < 0 {
            return Err(invalid("registration_px", format!("{} must be >= 0", self.registration_px)));
        }
        self.touch.validate().map_err(|m| invalid("touch", m))?;
        self.noise.validate()
    }

    fn intrinsics(&self) -> Result<PinholeIntrinsics, SimError> {
        PinholeIntrinsics::from_fov(self.hfov_deg.to_radians(), self.width, self.height)
            .map_err(|e| invalid("hfov_deg", e.to_string()))
    }

    /// Test frame `index`.
    pub fn test_frame(&self, index: u64) -> Result<TestFrame, SimError> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0x7e57 ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let (spec, rig, lighting) = row_end_scene(&mut rng, self.intrinsics()?);
        let renderer = Renderer { noise: self.noise, lighting, seed: rng.random() };
        let f = renderer.render(&spec.build()?, &rig, index);
        Ok(TestFrame { rgb: f.rgb, labels: f.labels, part: f.part })
    }

    /// Collateral frame `index`: a row end overgrown by the unfamiliar
    /// variety, seen from the cross aisle, with a box, a shelf, a pot, a
    /// pipe and a person standing beside it in random order.
    pub fn collateral_frame(&self, index: u64) -> Result<TestFrame, SimError> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0xc0_11a7 ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let length = rng.random_range(3.0..5.0);
        let row = |y: f64, overgrown: bool, rng: &mut ChaCha8Rng| RowSpec {
            from: [0.0, y],
            to: [length, y],
            spacing: rng.random_range(0.4..0.6),
            height: rng.random_range(0.8..1.3),
            leaf_reach: rng.random_range(0.3..0.55),
            variety: Variety::Common,
            end_overgrowth: if overgrown { rng.random_range(0.5..1.0) } else { 0.0 },
            end_variety: overgrown.then_some(Variety::Flowering),
        };
        let rows = vec![row(-1.0, false, &mut rng), row(0.0, true, &mut rng), row(1.0, false, &mut rng)];
        // One of each kind on a line across the view, beside the overgrowth.
        let mut slots = [-1.6, -0.8, 0.8, 1.6, 2.4];
        for i in (1..slots.len()).rev() {
            slots.swap(i, rng.random_range(0..=i));
        }
        let x = |rng: &mut ChaCha8Rng| length + rng.random_range(0.6..1.2);
        let mut objects = vec![
            ObjectSpec::Box {
                at: [x(&mut rng), slots[0]],
                size: [0.4, 0.4, 0.6],
                yaw_deg: rng.random_range(0.0..90.0),
            },
            ObjectSpec::Shelf {
                at: [x(&mut rng), slots[1]],
                size: [0.6, 0.4, 1.0],
                yaw_deg: rng.random_range(0.0..90.0),
            },
            ObjectSpec::Pot { at: [x(&mut rng), slots[2]] },
            ObjectSpec::Person { at: [x(&mut rng), slots[3]] },
        ];
        let pipe_x = x(&mut rng);
        let (y0, y1) = (slots[4] - 0.4, slots[4] + 0.4);
        objects.push(ObjectSpec::Pipe { from: [pipe_x, y0, 0.3], to: [pipe_x, y1, 0.3], radius: 0.05 });
        let spec = WorldSpec {
            seed: rng.random(),
            ground: if rng.random::<bool>() { GroundKind::Concrete } else { GroundKind::Soil },
            rows,
            objects,
        };
        let camera = Point3::new(length + rng.random_range(3.0..3.6), rng.random_range(-0.3..0.6), 0.7);
        let yaw = std::f64::consts::PI + rng.random_range(-0.2..0.2);
        let rig = CameraRig { intrinsics: self.intrinsics()?, t_map_camera: optical_pose(camera, yaw, 0.25) };
        let lighting = Lighting {
            sun_direction: [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.3..1.0)],
            sun: rng.random_range(0.55..0.85),
            ambient: rng.random_range(0.25..0.4),
            ..Lighting::default()
        };
        let renderer = Renderer { noise: self.noise, lighting, seed: rng.random() };
        let f = renderer.render(&spec.build()?, &rig, index);
        Ok(TestFrame { rgb: f.rgb, labels: f.labels, part: f.part })
    }

    /// Support pair `index`: a touch on a flowering plant part, sensed as
    /// the robot senses it. Scenes where no flowering part is in reach of
    /// the view are skipped (deterministically).
    pub fn support_pair(&self, index: u64) -> Result<SupportPair, SimError> {
        let k = self.intrinsics()?;
        for attempt in 0..50u64 {
            let seed = self.seed ^ 0x5_0bb ^ (index * 64 + attempt).wrapping_mul(0xA076_1D64_78BD_642F);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let (spec, rig, lighting) = row_end_scene(&mut rng, k);
            let world = spec.build()?;
            if let Some(pair) = self.touch_in(&world, &rig, lighting, &mut rng)? {
                return Ok(pair);
            }
        }
        Err(invalid("support", format!("no touchable flowering plant part in 50 scenes for pair {index}")))
    }

    fn touch_in(
        &self,
        world: &World,
        rig: &CameraRig,
        lighting: Lighting,
        rng: &mut ChaCha8Rng,
    ) -> Result<Option<SupportPair>, SimError> {
        let k = rig.intrinsics;
        let (w, h) = (k.width, k.height);
        // A flowering pixel in the middle of the view, within 1.8 m (the
        // robot stops close to what blocks it).
        let probe = Renderer { noise: SensorNoise::none(), lighting, seed: 0 }.render(world, rig, 0);
        let flowering = Variety::ALL.iter().position(|v| *v == Variety::Flowering).unwrap_or(2) as u8;
        let candidates: Vec<usize> = (0..(w * h) as usize)
            .filter(|&i| {
                let (col, row) = (i as u32 % w, i as u32 / w);
                probe.variety[i] == flowering
                    && probe.true_depth[i] < 1.8
                    && (w / 5..w * 4 / 5).contains(&col)
                    && (h / 5..h * 4 / 5).contains(&row)
            })
            .collect();
        if candidates.len() < 100 {
            return Ok(None);
        }
        let i = candidates[rng.random_range(0..candidates.len())];
        let (col, row) = (i as u32 % w, i as u32 / w);
        let hand = rig.t_map_camera * k.back_project_pixel(col, row, f64::from(probe.true_depth[i]));
        // The person stands on the camera's side of the plant, off to one side.
        let cam = Point3::from(rig.t_map_camera.translation.vector);
        let toward = (cam - hand).xy().normalize();
        let side = nalgebra::Vector2::new(-toward.y, toward.x) * if rng.random::<bool>() { 1.0 } else { -1.0 };
        let feet_xy = hand.xy() + toward * 0.3 + side * 0.4;
        let mut prims = Vec::new();
        person_shapes(Point3::new(feet_xy.x, feet_xy.y, 0.0), Some(hand), &mut prims);
        let scene = world.with_extra(&prims)?;
        if !scene.visible(&cam, &hand, 0.06) {
            return Ok(None);
        }

        let r = self.registration_px;
        let offset = loop {
            let o = [rng.random_range(-r..=r), rng.random_range(-r..=r)];
            if r == 0 || o != [0, 0] {
                break o;
            }
        };
        let renderer =
            Renderer { noise: SensorNoise { registration_offset: offset, ..self.noise }, lighting, seed: rng.random() };
        let pos = Normal::new(0.0, self.pose_sigma_m.max(1e-12)).map_err(|e| invalid("pose_sigma_m", e.to_string()))?;
        let ang = Normal::new(0.0, self.pose_sigma_deg.to_radians().max(1e-12))
            .map_err(|e| invalid("pose_sigma_deg", e.to_string()))?;
        let kp = Normal::new(0.0, self.keypoint_sigma_px.max(1e-12))
            .map_err(|e| invalid("keypoint_sigma_px", e.to_string()))?;
        let Some((hu, hv)) = k.project(&(rig.t_map_camera.inverse() * hand)) else { return Ok(None) };

        let mut frames = Vec::new();
        let mut sensed = Vec::new();
        // The pose error of one sensed frame (translation, then angles).
        let jitter = |rng: &mut ChaCha8Rng| {
            Isometry3::from_parts(
                Translation3::new(pos.sample(rng), pos.sample(rng), pos.sample(rng)),
                UnitQuaternion::from_euler_angles(ang.sample(rng), ang.sample(rng), ang.sample(rng)),
            )
        };
        for f in 0..self.touch_frames as u64 {
            let frame = renderer.render(&scene, rig, f);
            sensed.push((frame.depth.clone(), rig.t_map_camera * jitter(rng)));
            frames.push(frame);
        }
        let touch_err = |e: &dyn std::fmt::Display| invalid("touch", e.to_string());
        let mut map = fused(&sensed, &k)?;
        // The view before the person came, as the refiner keeps it: what
        // stands in front of it in the touch frames is the hand and arm.
        // Its own generator, so the touch frames' noise is what it was.
        let mut bg_rng = ChaCha8Rng::seed_from_u64(renderer.seed ^ 0xB6_0D);
        let before = renderer.render(world, rig, self.touch_frames as u64);
        let before_pose = rig.t_map_camera * jitter(&mut bg_rng);
        let earlier = [EarlierView { depth: &before.depth, intrinsics: &k, t_map_camera: &before_pose }];
        let mut noisy = vec![false; (w * h) as usize];
        for (depth, pose) in &sensed {
            let key = HandKeypoint { u: hu + kp.sample(rng), v: hv + kp.sample(rng), confidence: 0.9 };
            mark_touch(&mut map, &key, depth, &k, pose, &self.touch).map_err(|e| touch_err(&e))?;
            let mask =
                without_foreground(&interaction_mask(&map, depth, &k, pose), depth, &k, pose, &earlier, &self.touch);
            for (n, m) in noisy.iter_mut().zip(mask) {
                *n |= m;
            }
        }
        let last = frames.pop().expect("touch_frames >= 1");
        let clean: Vec<bool> =
            noisy.iter().zip(&last.labels).map(|(m, l)| *m && *l == SemanticClass::Plant as u8).collect();
        if !noisy.iter().any(|m| *m) || !clean.iter().any(|m| *m) {
            return Ok(None);
        }
        Ok(Some(SupportPair {
            rgb: last.rgb,
            labels: last.labels,
            noisy_mask: noisy,
            clean_mask: clean,
            registration_offset: offset,
        }))
    }

    /// The whole set; `progress` is called once per frame made.
    pub fn generate(&self, mut progress: impl FnMut()) -> Result<EvalSet, SimError> {
        self.validate()?;
        let mut test = Vec::new();
        for i in 0..self.test_frames as u64 {
            test.push(self.test_frame(i)?);
            progress();
        }
        let mut support = Vec::new();
        for i in 0..self.support_pairs as u64 {
            support.push(self.support_pair(i)?);
            progress();
        }
        let mut collateral = Vec::new();
        for i in 0..self.collateral_frames as u64 {
            collateral.push(self.collateral_frame(i)?);
            progress();
        }
        Ok(EvalSet { width: self.width, height: self.height, test, support, collateral })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::Part;

    fn small() -> EvalSetConfig {
        EvalSetConfig { test_frames: 1, support_pairs: 3, touch_frames: 3, collateral_frames: 2, ..Default::default() }
    }

    #[test]
    fn the_set_is_deterministic_and_its_masks_are_plausible() {
        let a = small().generate(|| ()).unwrap();
        let b = small().generate(|| ()).unwrap();
        assert_eq!(a.test[0].rgb, b.test[0].rgb);
        assert_eq!(a.support[0].noisy_mask, b.support[0].noisy_mask);
        let (mut plant, mut all) = (0.0, 0usize);
        for s in &a.support {
            let (clean_share, clean_n) = mask_plant_share(&s.clean_mask, &s.labels);
            let (noisy_share, noisy_n) = mask_plant_share(&s.noisy_mask, &s.labels);
            // The clean mask is the noisy one's plant pixels.
            assert_eq!(clean_share, 1.0);
            assert!(clean_n > 0 && clean_n <= noisy_n, "{clean_n} {noisy_n}");
            plant += noisy_share * noisy_n as f64;
            all += noisy_n;
        }
        // With the hand and arm left out (`without_foreground`), what the
        // noisy masks hold is mostly the touched plant.
        let share = plant / all as f64;
        assert!(share > 0.8, "noisy masks are {share} plant");
        // The test frame shows plants (the flowering overgrowth among them) and ground.
        for c in [SemanticClass::Plant as u8, SemanticClass::Ground as u8] {
            assert!(a.test[0].labels.contains(&c), "class {c} missing");
        }
        // Every collateral frame shows every kind of real obstacle.
        for f in &a.collateral {
            for p in [Part::Box, Part::Shelf, Part::Pot, Part::Pipe, Part::Person] {
                let n = f.part.iter().filter(|&&x| x == p.index()).count();
                assert!(n > 100, "{p:?}: {n} pixels");
            }
        }
    }

    #[test]
    fn bad_config_names_the_field() {
        let e = EvalSetConfig { width: 100, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("width"), "{e}");
        let e = EvalSetConfig { pose_sigma_m: f64::NAN, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("pose_sigma_m"), "{e}");
        let e = EvalSetConfig { test_frames: 0, ..Default::default() }.validate().unwrap_err();
        assert!(e.to_string().contains("test_frames"), "{e}");
    }
}
