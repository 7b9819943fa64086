//! How surfaces look: base colours, plant varieties and procedural texture.
//!
//! Texture is value noise in world coordinates (two octaves), so a leaf keeps
//! its pattern as the camera moves, and no class is separable by a single
//! colour: leaves vary in hue and brightness, pots and boxes come in greens
//! and browns, soil is brown-green.

use serde::{Deserialize, Serialize};

/// Plant varieties. The shipped model is trained mostly on `Common`; the
/// others differ in appearance, which is where it fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Variety {
    /// Healthy green foliage.
    #[default]
    Common,
    /// Pale yellow-green, ageing leaves.
    Yellowing,
    /// Purple-red foliage with pink flowers.
    Flowering,
    /// Very dark green, as in deep shade.
    Shadow,
}

impl Variety {
    /// All varieties, in a fixed order (index = label value in datasets).
    pub const ALL: [Variety; 4] = [Variety::Common, Variety::Yellowing, Variety::Flowering, Variety::Shadow];

    /// The variety's name in files.
    pub fn name(self) -> &'static str {
        match self {
            Variety::Common => "common",
            Variety::Yellowing => "yellowing",
            Variety::Flowering => "flowering",
            Variety::Shadow => "shadow",
        }
    }

    /// Leaf base colour (linear RGB, 0..1).
    pub fn leaf_colour(self) -> [f32; 3] {
        match self {
            Variety::Common => [0.18, 0.45, 0.12],
            Variety::Yellowing => [0.62, 0.60, 0.18],
            Variety::Flowering => [0.50, 0.16, 0.38],
            Variety::Shadow => [0.05, 0.14, 0.06],
        }
    }

    /// Secondary colour mixed in by the texture (veins, flowers, spots).
    pub fn accent_colour(self) -> [f32; 3] {
        match self {
            Variety::Common => [0.30, 0.58, 0.20],
            Variety::Yellowing => [0.50, 0.38, 0.12],
            Variety::Flowering => [0.92, 0.55, 0.75],
            Variety::Shadow => [0.10, 0.22, 0.10],
        }
    }
}

/// A surface's look.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Appearance {
    /// Base colour, linear RGB 0..1.
    pub base: [f32; 3],
    /// Colour the texture blends towards.
    pub accent: [f32; 3],
    /// Texture feature size, metres.
    pub texture_scale: f32,
    /// How far the texture blends towards the accent (0..1).
    pub texture_contrast: f32,
    /// The plant variety, for plant parts.
    pub variety: Option<Variety>,
}

impl Appearance {
    /// Leaves and branches of a variety.
    pub fn leaf(variety: Variety) -> Self {
        Self {
            base: variety.leaf_colour(),
            accent: variety.accent_colour(),
            texture_scale: 0.03,
            texture_contrast: 0.6,
            variety: Some(variety),
        }
    }

    /// A thick stem: woody, of the plant's variety.
    pub fn stem(variety: Variety) -> Self {
        Self {
            base: [0.30, 0.25, 0.12],
            accent: variety.leaf_colour(),
            texture_scale: 0.02,
            texture_contrast: 0.4,
            variety: Some(variety),
        }
    }

    /// A plain man-made surface of `base` colour with light texture.
    pub fn plain(base: [f32; 3]) -> Self {
        Self { base, accent: base.map(|c| c * 0.7), texture_scale: 0.1, texture_contrast: 0.25, variety: None }
    }

    /// Colour at world point `p` before lighting: the base colour blended
    /// towards the accent by fine noise, and its brightness varied by fine
    /// and coarse (0.4 m) noise, so neighbouring plants and leaves differ.
    pub fn albedo(&self, p: [f64; 3]) -> [f32; 3] {
        let s = f64::from(self.texture_scale.max(1e-3));
        let at = |f: f64| value_noise([p[0] / s * f, p[1] / s * f, p[2] / s * f]) as f32;
        let blend = ((0.65 * at(1.0) + 0.35 * at(3.1)) * 1.4 * self.texture_contrast).clamp(0.0, 1.0);
        let coarse = value_noise([p[0] / 0.4 + 17.0, p[1] / 0.4, p[2] / 0.4]) as f32;
        let brightness = 1.0 + self.texture_contrast * (0.6 * (at(1.7) - 0.5) + 0.5 * (coarse - 0.5));
        std::array::from_fn(|c| ((self.base[c] * (1.0 - blend) + self.accent[c] * blend) * brightness).clamp(0.0, 1.0))
    }
}

/// Per-axis multipliers of the lattice hash.
const LATTICE_MUL: [u64; 3] = [0x9E37_79B9_7F4A_7C15, 0xC2B2_AE3D_27D4_EB4F, 0x1656_67B1_9E37_79F9];

/// A deterministic hash of an integer lattice point to [0, 1), given its
/// coordinates already multiplied by [`LATTICE_MUL`].
#[inline]
fn lattice(hx: u64, hy: u64, hz: u64) -> f64 {
    let mut h = hx ^ hy ^ hz;
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    // Below 2^53 the signed conversion is exact, and much cheaper than the unsigned one.
    ((h >> 11) as i64) as f64 / (1u64 << 53) as f64
}

/// `v.floor()` without the library call baseline x86-64 makes of it;
/// exact below 2^63 (texture coordinates are metres over centimetres).
#[inline]
fn floor(v: f64) -> f64 {
    let t = v as i64 as f64;
    if t > v { t - 1.0 } else { t }
}

/// Trilinear value noise in [0, 1) with smoothstep interpolation.
pub fn value_noise(p: [f64; 3]) -> f64 {
    let mut w = [[0.0; 2]; 3];
    let mut h = [[0u64; 2]; 3];
    for a in 0..3 {
        let f = floor(p[a]);
        let x = p[a] - f;
        let t = x * x * (3.0 - 2.0 * x);
        w[a] = [1.0 - t, t];
        // The axis's two lattice coordinates, hashed once.
        let i = f as i64;
        h[a] = [(i as u64).wrapping_mul(LATTICE_MUL[a]), ((i + 1) as u64).wrapping_mul(LATTICE_MUL[a])];
    }
    let wxy = [w[0][0] * w[1][0], w[0][1] * w[1][0], w[0][0] * w[1][1], w[0][1] * w[1][1]];
    let mut acc = 0.0;
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                acc += wxy[dy * 2 + dx] * w[2][dz] * lattice(h[0][dx], h[1][dy], h[2][dz]);
            }
        }
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_deterministic_and_bounded() {
        for i in 0..1000 {
            let p = [f64::from(i) * 0.37, f64::from(i) * -0.11, 2.5];
            let n = value_noise(p);
            assert!((0.0..1.0).contains(&n));
            assert_eq!(n, value_noise(p));
        }
    }

    #[test]
    fn varieties_differ_in_colour() {
        for a in Variety::ALL {
            for b in Variety::ALL {
                if a != b {
                    let d: f32 = a.leaf_colour().iter().zip(b.leaf_colour()).map(|(x, y)| (x - y).abs()).sum();
                    assert!(d > 0.15, "{a:?} and {b:?} look alike");
                }
            }
        }
    }
}
