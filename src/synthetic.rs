//! A minimal analytic scene (flat ground and labelled boxes) that renders
//! exact depth and oracle semantics. It exists so that tests, benchmarks
//! and the README example can build realistic frames without the full
//! greenhouse simulator.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::camera::{DepthImage, PinholeIntrinsics};
use crate::frame::{Frame, FrameError, SemanticClass, SemanticImage, one_hot};
use crate::head::{CosineHead, HeadRow, RowOrigin};
use crate::keyframes::Keyframe;
use crate::scene_model::{FeatureMap, SceneOutput};

/// An axis-aligned box with a label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelledBox {
    /// Lower corner, map frame, metres.
    pub min: Point3<f64>,
    /// Upper corner, map frame, metres.
    pub max: Point3<f64>,
    /// Its class.
    pub class: SemanticClass,
    /// Its traversability probability.
    pub traversability: f32,
}

impl LabelledBox {
    /// A box from its corners.
    pub fn new(min: [f64; 3], max: [f64; 3], class: SemanticClass, traversability: f32) -> Self {
        Self { min: min.into(), max: max.into(), class, traversability }
    }

    /// Per depth pixel, whether its point lies in the box (1 cm of slack):
    /// a person detector's mask when the box stands for a person.
    pub fn mask_of(&self, depth: &DepthImage, k: &PinholeIntrinsics, t_map_camera: &Isometry3<f64>) -> Vec<bool> {
        let w = depth.width();
        (0..w * depth.height())
            .map(|i| {
                depth.get(i % w, i / w).is_some_and(|z| {
                    let p = t_map_camera * k.back_project_pixel(i % w, i / w, z);
                    (0..3).all(|a| p[a] >= self.min[a] - 0.01 && p[a] <= self.max[a] + 0.01)
                })
            })
            .collect()
    }

    /// Ray parameter of the first intersection (slab method), if any, with `t > 0`.
    fn intersect(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for a in 0..3 {
            let inv = 1.0 / d[a];
            let (mut ta, mut tb) = ((self.min[a] - o[a]) * inv, (self.max[a] - o[a]) * inv);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return None;
            }
        }
        (t0 > 0.0).then_some(t0)
    }
}

/// A greenhouse aisle seen from its start: plant rows 0.8 m either side
/// (leaves traversable), pots along them and an end wall 4 m ahead, so
/// that every return lies between about 0.5 and 4 m. The workload of the
/// fusion benchmark.
pub fn aisle_scene() -> SyntheticScene {
    let mut s = SyntheticScene { ground: true, boxes: Vec::new(), max_depth: 10.0 };
    for side in [-1.0, 1.0] {
        let (y0, y1) = if side < 0.0 { (-1.3, -0.8) } else { (0.8, 1.3) };
        s.boxes.push(LabelledBox::new([0.3, y0, 0.3], [4.0, y1, 1.4], SemanticClass::Plant, 0.8));
        for i in 0..6 {
            let x = 0.4 + 0.6 * f64::from(i);
            let (py0, py1) = if side < 0.0 { (-1.2, -0.9) } else { (0.9, 1.2) };
            s.boxes.push(LabelledBox::new([x, py0, 0.0], [x + 0.3, py1, 0.3], SemanticClass::ArtificialObject, 0.0));
        }
    }
    s.boxes.push(LabelledBox::new([4.0, -3.0, 0.0], [4.2, 3.0, 3.0], SemanticClass::ArtificialObject, 0.0));
    s
}

/// The camera pose used with [`aisle_scene`]: 0.6 m up at the origin,
/// looking along +x, tilted 0.3 rad down.
pub fn aisle_camera_pose() -> Isometry3<f64> {
    crate::camera::optical_pose(Point3::new(0.0, 0.0, 0.6), 0.0, 0.3)
}

/// Ground at z = 0 plus boxes.
#[derive(Debug, Clone, Default)]
pub struct SyntheticScene {
    /// Whether the ground plane exists.
    pub ground: bool,
    /// The boxes.
    pub boxes: Vec<LabelledBox>,
    /// Returns beyond this range are dropped (no return), metres.
    pub max_depth: f64,
}

impl SyntheticScene {
    /// Flat ground only, returns to 10 m.
    pub fn ground_only() -> Self {
        Self { ground: true, boxes: Vec::new(), max_depth: 10.0 }
    }

    /// Adds a box.
    pub fn with_box(mut self, b: LabelledBox) -> Self {
        self.boxes.push(b);
        self
    }

    /// Renders a frame: exact depth (no noise) and oracle semantics at
    /// `1/stride` resolution, each labelled pixel at `confidence`.
    pub fn render(
        &self,
        k: &PinholeIntrinsics,
        t_map_camera: &Isometry3<f64>,
        stride: u32,
        confidence: f32,
        stamp: f64,
    ) -> Result<Frame, FrameError> {
        let (w, h) = (k.width, k.height);
        let mut depth = vec![f32::NAN; w as usize * h as usize];
        let mut label = vec![(SemanticClass::Ground, 0.5f32); w as usize * h as usize];
        let o = Point3::from(t_map_camera.translation.vector);
        for row in 0..h {
            for col in 0..w {
                let ray_c = k.back_project_pixel(col, row, 1.0).coords;
                let d = t_map_camera.rotation * ray_c;
                let mut best = (f64::INFINITY, SemanticClass::Ground, 0.5);
                if self.ground && d.z < 0.0 {
                    best = (-o.z / d.z, SemanticClass::Ground, 0.5);
                }
                for b in &self.boxes {
                    if let Some(t) = b.intersect(&o, &d).filter(|&t| t < best.0) {
                        best = (t, b.class, b.traversability);
                    }
                }
                // t is the depth because ray_c has z = 1.
                if best.0.is_finite() && best.0 * ray_c.norm() <= self.max_depth {
                    let i = row as usize * w as usize + col as usize;
                    depth[i] = best.0 as f32;
                    label[i] = (best.1, best.2);
                }
            }
        }
        let mut sem = SemanticImage::uniform(w / stride, h / stride, SemanticClass::Ground, confidence, 0.5)?;
        for row in 0..h / stride {
            for col in 0..w / stride {
                // The label under the low-resolution pixel's centre.
                let (c, r) = (col * stride + stride / 2, row * stride + stride / 2);
                let (class, trav) = label[r as usize * w as usize + c as usize];
                sem.set(col, row, one_hot(class, confidence), trav);
            }
        }
        Ok(Frame {
            depth: DepthImage::new(w, h, depth)?,
            intrinsics: *k,
            t_map_camera: *t_map_camera,
            semantics: sem,
            stamp,
            people: None,
        })
    }
}

/// Feature dimension of the toy scene model ([`toy_head`], [`toy_features`]).
pub const TOY_DIM: usize = 4;

/// A cosine head for the toy features: plant along e0, artificial objects
/// along e1, ground along e2 (s = 16).
pub fn toy_head() -> CosineHead {
    let row = |class, i: usize| {
        let mut weight = vec![0.0; TOY_DIM];
        weight[i] = 1.0;
        HeadRow::new(class, RowOrigin::Base, weight)
    };
    let rows =
        vec![row(SemanticClass::Plant, 0), row(SemanticClass::ArtificialObject, 1), row(SemanticClass::Ground, 2)];
    CosineHead::new(TOY_DIM, 16.0, rows).expect("unit rows of one dimension")
}

/// The toy scene model's feature for a ground-truth class, as if every
/// plant were of a variety it never saw: plants come out closest to
/// "artificial object" (cos 0.6) but mostly along e3, a direction no base
/// row has; boxes along e1, ground along e2.
pub fn toy_features(class: SemanticClass) -> [f32; TOY_DIM] {
    match class {
        SemanticClass::Plant => [0.0, 0.6, 0.0, 0.8],
        SemanticClass::ArtificialObject => [0.0, 1.0, 0.0, 0.0],
        SemanticClass::Ground => [0.0, 0.0, 1.0, 0.0],
    }
}

impl SyntheticScene {
    /// A keyframe as a scene model would give it, without a network: each
    /// feature pixel is `feature` of the ground-truth class under it, the
    /// traversability that of the box (0.5 on the ground).
    pub fn render_keyframe(
        &self,
        k: &PinholeIntrinsics,
        t_map_camera: &Isometry3<f64>,
        stride: u32,
        stamp: f64,
        feature: impl Fn(SemanticClass) -> [f32; TOY_DIM],
    ) -> Result<Keyframe, Box<dyn std::error::Error + Send + Sync>> {
        let frame = self.render(k, t_map_camera, stride, 1.0, stamp)?;
        let sem = &frame.semantics;
        let (mut data, mut traversability) = (Vec::new(), Vec::new());
        for row in 0..sem.height() {
            for col in 0..sem.width() {
                data.extend(feature(SemanticClass::most_probable(sem.class_probs(col, row))));
                traversability.push(sem.traversability(col, row));
            }
        }
        let features = FeatureMap::new(sem.width(), sem.height(), TOY_DIM, data)?;
        Ok(Keyframe {
            output: SceneOutput::new(features, traversability)?,
            depth: frame.depth,
            intrinsics: *k,
            t_map_camera: *t_map_camera,
            stamp,
            people: None,
        })
    }
}
