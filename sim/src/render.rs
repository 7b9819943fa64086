//! The RGB-D camera: ray casting with Lambert shading, ground truth per
//! pixel, and the noise of a real RGB-D sensor.
//!
//! Noise model (all deterministic by seed and frame index):
//! - depth noise: Gaussian with σ = `depth_sigma_at_1m` · z² (z in metres);
//! - missing returns: at random (`missing_rate`), more often at grazing
//!   angles (`grazing_missing`, when |cos θ| < 0.25), and beyond `max_depth`;
//! - flying pixels: where depth jumps by more than `edge_threshold` between
//!   neighbours, a pixel takes a value between the two (`flying_pixel_rate`);
//! - registration offset: the depth image is shifted by
//!   `registration_offset` pixels against the colour image, as a slightly
//!   wrong extrinsic calibration does;
//! - colour noise: Gaussian, σ = `rgb_sigma` (0..1 scale).

use nalgebra::{Isometry3, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::World;
use crate::appearance::Variety;
use crate::tile_rays::TileRays;
use crate::world::RayHit;
use plantnav::camera::{DepthImage, PinholeIntrinsics};
use plantnav::frame::SemanticClass;

/// Edge of the pixel tiles whose rays are cast together, pixels (8 and 12
/// were slower: more walks of the BVH; 32 too: more candidates a ray).
const TILE: usize = 16;

/// Per pixel: the unit ray (map frame) with its camera ray's length at
/// depth 1, what it hit, the cosine of its incidence, and the sensor's
/// depth before registration.
#[derive(Default)]
struct PixelRays {
    rays: Vec<(Vector3<f64>, f64)>,
    hits: Vec<Option<RayHit>>,
    cos: Vec<f32>,
    raw: Vec<f32>,
}

thread_local! {
    /// Kept from frame to frame: 6 MB of fresh pages a frame cost a tenth
    /// of the frame in page faults.
    static SCRATCH: std::cell::RefCell<PixelRays> = std::cell::RefCell::default();
}

/// Label value for pixels that see nothing (sky, beyond range).
pub const NO_LABEL: u8 = 255;

/// RGB-D sensor noise settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorNoise {
    /// Depth noise σ at 1 m; σ grows with z².
    pub depth_sigma_at_1m: f64,
    /// Probability that a pixel has no return.
    pub missing_rate: f64,
    /// Probability of no return at grazing angles.
    pub grazing_missing: f64,
    /// Probability that a pixel at a depth edge is a flying pixel.
    pub flying_pixel_rate: f64,
    /// Depth jump that makes an edge, metres.
    pub edge_threshold: f64,
    /// Shift of the depth image against the colour image `[dx, dy]`, pixels.
    pub registration_offset: [i32; 2],
    /// Colour noise σ (0..1 scale).
    pub rgb_sigma: f64,
    /// No returns beyond this range, metres.
    pub max_depth: f64,
}

impl Default for SensorNoise {
    fn default() -> Self {
        Self {
            depth_sigma_at_1m: 0.002,
            missing_rate: 0.01,
            grazing_missing: 0.5,
            flying_pixel_rate: 0.5,
            edge_threshold: 0.15,
            registration_offset: [2, 1],
            rgb_sigma: 0.01,
            max_depth: 8.0,
        }
    }
}

impl SensorNoise {
    /// No noise at all: exact depth, registered, every return.
    pub fn none() -> Self {
        Self {
            depth_sigma_at_1m: 0.0,
            missing_rate: 0.0,
            grazing_missing: 0.0,
            flying_pixel_rate: 0.0,
            edge_threshold: 0.15,
            registration_offset: [0, 0],
            rgb_sigma: 0.0,
            max_depth: 8.0,
        }
    }

    /// Checks the ranges; the error names the field.
    pub fn validate(&self) -> Result<(), crate::SimError> {
        let bad = |f: &str, m: String| Err(crate::SimError::Invalid { field: format!("noise.{f}"), message: m });
        for (f, v) in [
            ("missing_rate", self.missing_rate),
            ("grazing_missing", self.grazing_missing),
            ("flying_pixel_rate", self.flying_pixel_rate),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(f, format!("{v} must be in [0, 1]"));
            }
        }
        for (f, v) in [
            ("depth_sigma_at_1m", self.depth_sigma_at_1m),
            ("rgb_sigma", self.rgb_sigma),
            ("edge_threshold", self.edge_threshold),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(f, format!("{v} must be >= 0"));
            }
        }
        if !(self.max_depth.is_finite() && (MIN_RANGE_M..=MAX_RANGE_M).contains(&self.max_depth)) {
            return bad("max_depth", format!("{} must be in [{MIN_RANGE_M}, {MAX_RANGE_M}] m", self.max_depth));
        }
        let [dx, dy] = self.registration_offset;
        if dx.unsigned_abs() > MAX_REGISTRATION_PX || dy.unsigned_abs() > MAX_REGISTRATION_PX {
            return bad(
                "registration_offset",
                format!("{:?} px: each shift must be within ±{MAX_REGISTRATION_PX} px", self.registration_offset),
            );
        }
        Ok(())
    }
}

/// Shortest and longest `max_depth`, metres: depth cameras see from tens
/// of centimetres to tens of metres; outside that the range is a typo.
const MIN_RANGE_M: f64 = 0.3;
const MAX_RANGE_M: f64 = 100.0;
/// Largest depth-to-colour shift, pixels: real misregistration is a few.
const MAX_REGISTRATION_PX: u32 = 32;

impl Lighting {
    /// Checks that every value is finite and in range; the error names the key.
    pub fn validate(&self) -> Result<(), crate::SimError> {
        let bad = |f: &str, m: String| Err(crate::SimError::Invalid { field: format!("lighting.{f}"), message: m });
        for (f, v) in [("sun", self.sun), ("ambient", self.ambient)] {
            if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
                return bad(f, format!("{v} must be in [0, 10]"));
            }
        }
        if !self.sky.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v)) {
            return bad("sky", format!("{:?} must be three values in [0, 1]", self.sky));
        }
        let d = self.sun_direction;
        if !(d.iter().all(|v| v.is_finite() && v.abs() <= 1e6) && d.iter().any(|v| *v != 0.0)) {
            return bad("sun_direction", format!("{d:?} must be a finite, non-zero direction"));
        }
        Ok(())
    }
}

/// Sun and sky.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Lighting {
    /// Direction towards the sun, map frame (normalised on use).
    pub sun_direction: [f64; 3],
    /// Sun strength.
    pub sun: f32,
    /// Ambient light.
    pub ambient: f32,
    /// Colour of pixels that see nothing.
    pub sky: [f32; 3],
}

impl Default for Lighting {
    fn default() -> Self {
        Self { sun_direction: [0.4, 0.3, 0.85], sun: 0.75, ambient: 0.35, sky: [0.80, 0.85, 0.90] }
    }
}

/// A camera: intrinsics and where it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraRig {
    /// Intrinsics of the colour (and registered depth) image.
    pub intrinsics: PinholeIntrinsics,
    /// Camera pose, map frame (optical convention).
    pub t_map_camera: Isometry3<f64>,
}

/// One rendered frame with its ground truth.
#[derive(Debug, Clone)]
pub struct RenderedFrame {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Colour, sRGB, row-major.
    pub rgb: Vec<[u8; 3]>,
    /// Depth as the sensor delivers it: noisy, registered with an offset.
    pub depth: DepthImage,
    /// Exact depth per colour pixel (NaN where nothing), for tests.
    pub true_depth: Vec<f32>,
    /// Ground-truth class per colour pixel (`SemanticClass as u8`, [`NO_LABEL`]).
    pub labels: Vec<u8>,
    /// Ground-truth traversability per colour pixel (0 or 1, [`NO_LABEL`]).
    pub traversable: Vec<u8>,
    /// Plant variety per colour pixel (index into [`Variety::ALL`], [`NO_LABEL`]).
    pub variety: Vec<u8>,
    /// Part kind per colour pixel (index into [`Part::ALL`], [`NO_LABEL`] for
    /// the ground and the sky).
    pub part: Vec<u8>,
}

impl RenderedFrame {
    /// Fraction of pixels with a valid depth return.
    pub fn valid_depth_fraction(&self) -> f64 {
        let d = self.depth.data();
        d.iter().filter(|v| plantnav::camera::is_valid_depth(**v)).count() as f64 / d.len() as f64
    }
}

/// Renders frames of a world.
#[derive(Debug, Clone, Copy, Default)]
pub struct Renderer {
    /// Sensor noise.
    pub noise: SensorNoise,
    /// Light.
    pub lighting: Lighting,
    /// Base seed; frame `i` uses `seed ⊕ i`.
    pub seed: u64,
}

/// Linear 0..1 to 8-bit gamma 2.2, through a table (powf per channel per
/// pixel was a tenth of the frame time).
fn srgb(c: f32) -> u8 {
    static TABLE: std::sync::OnceLock<[u8; 4096]> = std::sync::OnceLock::new();
    let t = TABLE.get_or_init(|| std::array::from_fn(|i| ((i as f32 / 4095.0).powf(1.0 / 2.2) * 255.0).round() as u8));
    t[(c.clamp(0.0, 1.0) * 4095.0) as usize]
}

impl Renderer {
    /// Renders frame number `index` (which picks the noise) of `world` seen by `rig`.
    pub fn render(&self, world: &World, rig: &CameraRig, index: u64) -> RenderedFrame {
        let k = &rig.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let n = w * h;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let sun = Vector3::from(self.lighting.sun_direction).normalize();
        let origin = Point3::from(rig.t_map_camera.translation.vector);
        let ground = world.ground_appearance();
        let mut out = RenderedFrame {
            width: k.width,
            height: k.height,
            rgb: vec![[0; 3]; n],
            depth: DepthImage::new(k.width, k.height, vec![f32::NAN; n]).expect("non-empty"),
            true_depth: vec![f32::NAN; n],
            labels: vec![NO_LABEL; n],
            traversable: vec![NO_LABEL; n],
            variety: vec![NO_LABEL; n],
            part: vec![NO_LABEL; n],
        };
        // max(0): a NaN or negative sigma (unvalidated settings) means no noise, not a panic.
        let rgb_noise = Normal::new(0.0, self.noise.rgb_sigma.max(0.0)).expect("sigma is finite and >= 0");
        // Per pixel: the unit ray (map frame) and the length of its camera
        // ray at depth 1.
        let ray = |col: usize, row: usize| {
            let ray_c = k.back_project_pixel(col as u32, row as u32, 1.0).coords;
            let dir_len = ray_c.norm();
            (rig.t_map_camera.rotation * (ray_c / dir_len), dir_len)
        };
        // Hits a tile at a time (see `TileRays`), shading in pixel order
        // after, so that the noise falls on the same pixels.
        let PixelRays { mut rays, mut hits, mut cos, mut raw } = SCRATCH.take();
        cos.clear();
        cos.resize(n, 1.0);
        rays.clear();
        rays.extend((0..n).map(|i| ray(i % w, i / w)));
        hits.clear();
        hits.resize(n, None);
        let mut tile = TileRays::default();
        for r0 in (0..h).step_by(TILE) {
            for c0 in (0..w).step_by(TILE) {
                let (r1, c1) = ((r0 + TILE).min(h) - 1, (c0 + TILE).min(w) - 1);
                let corners = [(c0, r0), (c1, r0), (c1, r1), (c0, r1)].map(|(c, r)| rays[r * w + c].0);
                tile.collect(world, origin, corners, self.noise.max_depth);
                for row in r0..=r1 {
                    for col in c0..=c1 {
                        hits[row * w + col] = tile.cast(world, &rays[row * w + col].0);
                    }
                }
            }
        }
        for row in 0..h {
            for col in 0..w {
                let i = row * w + col;
                let (dir, dir_len) = rays[i];
                let mut colour = self.lighting.sky;
                if let Some(hit) = hits[i] {
                    let p = origin + dir * hit.toi;
                    let (appearance, class, traversable, part) = match hit.primitive {
                        Some(j) => {
                            let q = &world.primitives()[j];
                            (q.appearance, q.class, q.traversable, q.part.index())
                        }
                        None => (ground, SemanticClass::Ground, true, NO_LABEL),
                    };
                    let albedo = appearance.albedo([p.x, p.y, p.z]);
                    let lambert = hit.normal.dot(&sun).max(0.0) as f32;
                    let light = self.lighting.ambient + self.lighting.sun * lambert;
                    colour = albedo.map(|a| a * light);
                    out.true_depth[i] = (hit.toi / dir_len) as f32;
                    cos[i] = hit.normal.dot(&dir).abs() as f32;
                    out.labels[i] = class as u8;
                    out.traversable[i] = u8::from(traversable);
                    out.part[i] = part;
                    out.variety[i] = appearance
                        .variety
                        .map_or(NO_LABEL, |v| Variety::ALL.iter().position(|&x| x == v).unwrap_or(0) as u8);
                }
                out.rgb[i] = colour.map(|c| srgb(c + rgb_noise.sample(&mut rng) as f32));
            }
        }
        let depth = self.sensor_depth(&out.true_depth, &cos, w, h, &mut rng, &mut raw);
        out.depth = DepthImage::new(k.width, k.height, depth).expect("sized");
        SCRATCH.set(PixelRays { rays, hits, cos, raw });
        out
    }

    /// Applies the depth noise model to exact depths.
    /// `raw` is scratch space for the depth before registration.
    fn sensor_depth(
        &self,
        truth: &[f32],
        cos: &[f32],
        w: usize,
        h: usize,
        rng: &mut ChaCha8Rng,
        raw: &mut Vec<f32>,
    ) -> Vec<f32> {
        let nz = &self.noise;
        let unit = Normal::new(0.0, 1.0).expect("unit normal");
        raw.clear();
        raw.resize(w * h, f32::NAN);
        for row in 0..h {
            for col in 0..w {
                let i = row * w + col;
                let z = truth[i];
                if !z.is_finite() {
                    continue;
                }
                if rng.random::<f64>() < nz.missing_rate || (cos[i] < 0.25 && rng.random::<f64>() < nz.grazing_missing)
                {
                    continue;
                }
                // Flying pixels: at a jump, land somewhere between the two surfaces.
                let mut d = f64::from(z);
                if nz.flying_pixel_rate > 0.0 {
                    for (dc, dr) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
                        let (c2, r2) = (col as i64 + dc, row as i64 + dr);
                        if c2 < 0 || r2 < 0 || c2 >= w as i64 || r2 >= h as i64 {
                            continue;
                        }
                        let z2 = f64::from(truth[r2 as usize * w + c2 as usize]);
                        if z2.is_finite() && z2 - d > nz.edge_threshold && rng.random::<f64>() < nz.flying_pixel_rate {
                            d += rng.random::<f64>() * (z2 - d);
                            break;
                        }
                    }
                }
                d += nz.depth_sigma_at_1m * d * d * unit.sample(rng);
                if d > 0.0 && d <= nz.max_depth {
                    raw[i] = d as f32;
                }
            }
        }
        // Registration error: the depth that belongs to colour pixel (c, r) is reported at (c + dx, r + dy).
        let [dx, dy] = nz.registration_offset;
        let mut registered = vec![f32::NAN; w * h];
        for row in 0..h as i64 {
            for col in 0..w as i64 {
                let (sc, sr) = (col - i64::from(dx), row - i64::from(dy));
                if sc >= 0 && sr >= 0 && sc < w as i64 && sr < h as i64 {
                    registered[(row * w as i64 + col) as usize] = raw[(sr * w as i64 + sc) as usize];
                }
            }
        }
        registered
    }
}
