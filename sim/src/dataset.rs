//! Randomised scenes for training the scene model: layouts, lighting,
//! camera poses and plant varieties with chosen proportions, deterministic
//! by seed. `examples/export_dataset.rs` writes them to disk.

use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::appearance::Variety;
use crate::render::{CameraRig, Lighting, RenderedFrame, Renderer, SensorNoise};
use crate::world::{GroundKind, ObjectSpec, RowSpec, WorldSpec};
use plantnav::camera::{PinholeIntrinsics, optical_pose};

/// What to generate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Relative frequency of each variety, in [`Variety::ALL`] order. The
    /// default is mostly the common variety, as in a real deployment.
    pub variety_weights: [f64; 4],
    /// Sensor noise.
    pub noise: SensorNoise,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            width: 320,
            height: 240,
            hfov_deg: 87.0,
            variety_weights: [0.85, 0.05, 0.05, 0.05],
            noise: SensorNoise::default(),
        }
    }
}

/// One generated sample and how it was made.
#[derive(Debug, Clone)]
pub struct Sample {
    /// The frame with its ground truth.
    pub frame: RenderedFrame,
    /// The camera.
    pub rig: CameraRig,
    /// The scene it shows.
    pub world: WorldSpec,
}

fn pick_variety(rng: &mut ChaCha8Rng, weights: &[f64; 4]) -> Variety {
    let total: f64 = weights.iter().sum();
    let mut x = rng.random::<f64>() * total;
    for (v, w) in Variety::ALL.iter().zip(weights) {
        if x < *w {
            return *v;
        }
        x -= w;
    }
    Variety::Common
}

impl DatasetConfig {
    /// Checks sizes and weights.
    pub fn validate(&self) -> Result<(), SimError> {
        if self.width < 8 || self.height < 8 {
            return Err(SimError::Invalid {
                field: "width/height".into(),
                message: format!("{}x{} is too small", self.width, self.height),
            });
        }
        if self.variety_weights.iter().any(|w| !(w.is_finite() && *w >= 0.0))
            || self.variety_weights.iter().sum::<f64>() <= 0.0
        {
            return Err(SimError::Invalid {
                field: "variety_weights".into(),
                message: format!("{:?} must be >= 0 and not all 0", self.variety_weights),
            });
        }
        self.noise.validate()
    }

    /// Sample `index` of the dataset with this `seed` (the same pair always
    /// gives the same sample).
    pub fn sample(&self, seed: u64, index: u64) -> Result<Sample, SimError> {
        self.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ index.wrapping_mul(0xA076_1D64_78BD_642F));
        let spacing = rng.random_range(1.2..1.9);
        let n_rows = rng.random_range(2..=4);
        let length = rng.random_range(4.0..8.0);
        let rows = (0..n_rows)
            .map(|r| {
                let y = (f64::from(r) - f64::from(n_rows - 1) / 2.0) * spacing;
                let variety = pick_variety(&mut rng, &self.variety_weights);
                let overgrown = rng.random::<f64>() < 0.3;
                RowSpec {
                    from: [0.0, y],
                    to: [length, y],
                    spacing: rng.random_range(0.4..0.6),
                    height: rng.random_range(0.8..1.4),
                    leaf_reach: rng.random_range(0.3..0.6),
                    variety,
                    end_overgrowth: if overgrown { rng.random_range(0.4..1.2) } else { 0.0 },
                    end_variety: overgrown.then(|| pick_variety(&mut rng, &self.variety_weights)),
                }
            })
            .collect();
        let mut objects = Vec::new();
        for _ in 0..rng.random_range(0..4) {
            let at = [rng.random_range(-1.0..length + 1.5), rng.random_range(-3.0..3.0)];
            objects.push(match rng.random_range(0..4) {
                0 => ObjectSpec::Box {
                    at,
                    size: [rng.random_range(0.3..0.8), rng.random_range(0.3..0.8), rng.random_range(0.2..0.9)],
                    yaw_deg: rng.random_range(0.0..90.0),
                },
                1 => ObjectSpec::Shelf { at, size: [0.8, 0.5, 1.2], yaw_deg: rng.random_range(0.0..90.0) },
                2 => ObjectSpec::Person { at },
                _ => ObjectSpec::Pot { at },
            });
        }
        let y_wall = f64::from(n_rows) * spacing / 2.0 + 0.6;
        for y in [-y_wall, y_wall] {
            objects.push(ObjectSpec::Pipe { from: [-2.0, y, 0.15], to: [length + 3.0, y, 0.15], radius: 0.035 });
        }
        let world = WorldSpec {
            seed: rng.random(),
            ground: if rng.random::<bool>() { GroundKind::Concrete } else { GroundKind::Soil },
            rows,
            objects,
        };
        // A camera in an aisle or a cross aisle, looking along or across the rows.
        let aisle = (rng.random_range(0..n_rows.max(2) - 1) as f64 + 0.5 - f64::from(n_rows - 1) / 2.0) * spacing;
        let (pos, yaw) = if rng.random::<bool>() {
            ([rng.random_range(-1.0..length * 0.6), aisle], rng.random_range(-0.4..0.4))
        } else {
            (
                [length + rng.random_range(0.6..1.0), rng.random_range(-2.0..2.0)],
                std::f64::consts::FRAC_PI_2 * if rng.random::<bool>() { 1.0 } else { -1.0 }
                    + rng.random_range(-0.6..0.6),
            )
        };
        let camera = Point3::new(pos[0], pos[1], rng.random_range(0.4..0.9));
        let k = PinholeIntrinsics::from_fov(self.hfov_deg.to_radians(), self.width, self.height)
            .map_err(|e| SimError::Invalid { field: "hfov_deg".into(), message: e.to_string() })?;
        let rig = CameraRig { intrinsics: k, t_map_camera: optical_pose(camera, yaw, rng.random_range(0.1..0.45)) };
        let sun = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.3..1.0)];
        let lighting = Lighting {
            sun_direction: sun,
            sun: rng.random_range(0.5..0.9),
            ambient: rng.random_range(0.2..0.45),
            ..Lighting::default()
        };
        let renderer = Renderer { noise: self.noise, lighting, seed: rng.random() };
        let frame = renderer.render(&world.build()?, &rig, index);
        Ok(Sample { frame, rig, world })
    }
}
