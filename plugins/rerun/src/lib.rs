//! # plantnav-rerun
//!
//! Shows every stage of the plantnav pipeline in [Rerun](https://rerun.io):
//! a [`RerunSink`] implements the core's [`LogSink`] over a
//! `rerun::RecordingStream`, saving an `.rrd` file or streaming to a viewer.
//!
//! Entity paths (map frame `world`, right-handed, z up):
//! - `world/camera` — camera pose and pinhole; under it `rgb`, `depth`,
//!   `segmentation` (classes, with an annotation context), `traversability`
//!   and `hand` (the detected keypoint);
//! - `world/voxels/<tx>_<ty>` — occupied voxels as boxes coloured by class
//!   (what the robot's body met in [`CONTACT_COLOUR`]),
//!   one entity per 1 m tile, re-logged only when a column in it changed;
//! - `world/costmap` — the costmap as a textured quad; `costmap` — as an image;
//! - `world/robot` (pose) and `world/robot/footprint`, `world/path`;
//! - `events` — stuck moments and decisions; `timings/<stage>` — milliseconds.
//!
//! Timelines: `frame` (sequence) and `time` (seconds).

use std::collections::BTreeSet;

use plantnav::camera::{DepthImage, PinholeIntrinsics};
use plantnav::costmap::Costmap2D;
use plantnav::frame::{NUM_CLASSES, SemanticClass, SemanticImage};
use plantnav::log_sink::{EventLevel, LogSink};
use plantnav::voxel_map::VoxelMap;
use rerun::{RecordingStream, RecordingStreamBuilder};

pub use rerun;

/// What went wrong opening or writing a recording.
#[derive(Debug, thiserror::Error)]
pub enum RerunSinkError {
    /// The recording stream could not be created.
    #[error("rerun: {0}")]
    Stream(#[from] rerun::RecordingStreamError),
}

/// Tile edge for voxel entities, metres.
const TILE: f64 = 1.0;

/// Class colours, in channel order (plant, artificial_object, ground).
pub const CLASS_COLOURS: [[u8; 3]; NUM_CLASSES] = [[40, 200, 40], [220, 50, 50], [150, 150, 150]];

/// The colour of voxels the robot's body met (lethal whatever their class:
/// one never seen has a uniform class, which would draw as plant).
pub const CONTACT_COLOUR: [u8; 3] = [230, 0, 230];

/// The label imprinted rows are shown with in the segmentation's annotation context.
pub const IMPRINTED_PLANT_LABEL: u16 = 3;

/// A [`LogSink`] that writes to a Rerun recording.
pub struct RerunSink {
    rec: RecordingStream,
    warned: bool,
    image_width: u32,
    /// Pixels of the next semantic image that imprinted rows win.
    imprinted: Option<(u32, u32, Vec<bool>)>,
}

impl RerunSink {
    /// A sink over an existing stream (e.g. a memory stream in tests);
    /// logs the static parts (coordinates, annotation context, blueprint).
    pub fn new(rec: RecordingStream) -> Self {
        let mut sink = Self { rec, warned: false, image_width: 0, imprinted: None };
        sink.log_static();
        sink
    }

    /// A sink saving to an `.rrd` file.
    pub fn save(path: &std::path::Path) -> Result<Self, RerunSinkError> {
        Ok(Self::new(RecordingStreamBuilder::new("plantnav").save(path)?))
    }

    /// A sink streaming to a running viewer, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    pub fn connect(url: &str) -> Result<Self, RerunSinkError> {
        Ok(Self::new(RecordingStreamBuilder::new("plantnav").connect_grpc_opts(url)?))
    }

    /// The underlying stream.
    pub fn stream(&self) -> &RecordingStream {
        &self.rec
    }

    /// Flushes everything logged so far (call before exiting).
    pub fn flush(&self) {
        // A failed flush has nowhere better to go than a log line.
        if let Err(e) = self.rec.flush_blocking() {
            eprintln!("rerun: flush failed: {e}");
        }
    }

    /// Logging never stops the robot: the first failure is reported, the rest dropped.
    fn report(&mut self, result: rerun::RecordingStreamResult<()>) {
        if let Err(e) = result
            && !self.warned
        {
            self.warned = true;
            eprintln!("rerun: logging failed (further errors are not shown): {e}");
        }
    }

    fn log_static(&mut self) {
        let classes: Vec<rerun::datatypes::AnnotationInfo> = SemanticClass::ALL
            .iter()
            .map(|c| {
                let [r, g, b] = CLASS_COLOURS[*c as usize];
                (*c as u16, c.name(), rerun::Rgba32::from_rgb(r, g, b)).into()
            })
            .chain(std::iter::once(
                (IMPRINTED_PLANT_LABEL, "plant (imprinted)", rerun::Rgba32::from_rgb(120, 255, 120)).into(),
            ))
            .collect();
        let r = self.rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP());
        self.report(r);
        let r = self.rec.log_static("world/camera/segmentation", &rerun::AnnotationContext::new(classes));
        self.report(r);
        let r = blueprint().send(&self.rec, rerun::blueprint::BlueprintActivation::default());
        self.report(r);
    }
}

/// The layout: the 3D map beside the camera, the costmap, the timings and the events.
pub fn blueprint() -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        Blueprint, Horizontal, Spatial2DView, Spatial3DView, TextLogView, TimeSeriesView, Vertical,
    };
    Blueprint::new(Horizontal::new([
        Spatial3DView::new("map").with_origin("world").into(),
        Vertical::new([
            Spatial2DView::new("camera").with_origin("world/camera").into(),
            Spatial2DView::new("costmap").with_origin("costmap").into(),
            TimeSeriesView::new("timings (ms)").with_origin("timings").into(),
            TextLogView::new("events").with_origin("events").into(),
        ])
        .into(),
    ]))
}

fn quat(q: &nalgebra::UnitQuaternion<f64>) -> rerun::Quaternion {
    rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32])
}

fn translation(t: &nalgebra::Isometry3<f64>) -> [f32; 3] {
    let v = t.translation.vector;
    [v.x as f32, v.y as f32, v.z as f32]
}

impl LogSink for RerunSink {
    fn set_time(&mut self, frame: u64, seconds: f64) {
        self.rec.set_time_sequence("frame", frame as i64);
        self.rec.set_duration_secs("time", seconds);
    }

    fn camera(&mut self, k: &PinholeIntrinsics, t_map_camera: &nalgebra::Isometry3<f64>) {
        let pose =
            rerun::Transform3D::from_translation_rotation(translation(t_map_camera), quat(&t_map_camera.rotation));
        let r = self.rec.log("world/camera", &pose);
        self.report(r);
        let pinhole = rerun::Pinhole::from_focal_length_and_resolution(
            [k.fx as f32, k.fy as f32],
            [k.width as f32, k.height as f32],
        )
        .with_principal_point([k.cx as f32, k.cy as f32])
        .with_image_plane_distance(0.3);
        let r = self.rec.log("world/camera", &pinhole);
        self.report(r);
    }

    fn rgb(&mut self, width: u32, height: u32, rgb: &[[u8; 3]]) {
        self.image_width = width;
        let bytes: Vec<u8> = rgb.iter().flatten().copied().collect();
        let r = self.rec.log("world/camera/rgb", &rerun::Image::from_rgb24(bytes, [width, height]));
        self.report(r);
    }

    fn depth(&mut self, depth: &DepthImage) {
        let bytes: Vec<u8> = depth
            .data()
            .iter()
            .flat_map(|d| if plantnav::camera::is_valid_depth(*d) { *d } else { 0.0 }.to_le_bytes())
            .collect();
        let image = rerun::DepthImage::from_data_type_and_bytes(
            bytes,
            [depth.width(), depth.height()],
            rerun::ChannelDatatype::F32,
        )
        .with_meter(1.0);
        let r = self.rec.log("world/camera/depth", &image);
        self.report(r);
    }

    fn semantics(&mut self, s: &SemanticImage) {
        // Shown at the colour image's resolution so that the camera views overlay.
        let k = if self.image_width >= s.width() && self.image_width.is_multiple_of(s.width()) {
            self.image_width / s.width()
        } else {
            1
        };
        let (w, h) = (s.width() * k, s.height() * k);
        let imprinted = self.imprinted.take().filter(|(iw, ih, _)| (*iw, *ih) == (s.width(), s.height()));
        let mut classes = Vec::with_capacity((w * h) as usize);
        let mut trav = Vec::with_capacity((w * h) as usize);
        for row in 0..h {
            for col in 0..w {
                let (col, row) = (col / k, row / k);
                let p = s.class_probs(col, row);
                let best = (0..NUM_CLASSES).max_by(|&a, &b| p[a].total_cmp(&p[b])).unwrap_or(0);
                let won = imprinted.as_ref().is_some_and(|(iw, _, m)| m[(row * iw + col) as usize]);
                classes.push(if won && best == SemanticClass::Plant as usize {
                    IMPRINTED_PLANT_LABEL as u8
                } else {
                    best as u8
                });
                trav.push((s.traversability(col, row) * 255.0).round() as u8);
            }
        }
        let seg = rerun::SegmentationImage::new(
            classes,
            rerun::datatypes::ImageFormat::segmentation([w, h], rerun::ChannelDatatype::U8),
        );
        let r = self.rec.log("world/camera/segmentation", &seg);
        self.report(r);
        let r = self.rec.log(
            "world/camera/traversability",
            &rerun::Image::from_color_model_and_bytes(trav, [w, h], rerun::ColorModel::L, rerun::ChannelDatatype::U8),
        );
        self.report(r);
    }

    fn imprinted_pixels(&mut self, width: u32, height: u32, won: &[bool]) {
        if won.len() == (width * height) as usize {
            self.imprinted = Some((width, height, won.to_vec()));
        }
    }

    fn mask(&mut self, name: &str, width: u32, height: u32, values: &[f32]) {
        if values.len() != (width * height) as usize {
            return;
        }
        // At the colour image's resolution, like the segmentation, so the views overlay.
        let k = if self.image_width >= width && self.image_width.is_multiple_of(width) {
            self.image_width / width
        } else {
            1
        };
        let (w, h) = (width * k, height * k);
        let bytes: Vec<u8> = (0..h)
            .flat_map(|r| (0..w).map(move |c| (r / k) * width + c / k))
            .map(|i| (values[i as usize].clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect();
        let image =
            rerun::Image::from_color_model_and_bytes(bytes, [w, h], rerun::ColorModel::L, rerun::ChannelDatatype::U8);
        let r = self.rec.log(format!("world/camera/{name}_mask"), &image);
        self.report(r);
    }

    fn hand_keypoint(&mut self, u: f64, v: f64, confidence: f64) {
        let points = rerun::Points2D::new([[u as f32, v as f32]])
            .with_radii([4.0])
            .with_colors([rerun::Color::from_rgb(255, 200, 0)])
            .with_labels([format!("hand {confidence:.2}")]);
        let r = self.rec.log("world/camera/hand", &points);
        self.report(r);
    }

    fn voxels(&mut self, map: &VoxelMap, changed: &[(i32, i32)]) {
        let s = map.voxel_size();
        let tiles: BTreeSet<(i64, i64)> = changed
            .iter()
            .map(|&(x, y)| {
                (((f64::from(x) + 0.5) * s / TILE).floor() as i64, ((f64::from(y) + 0.5) * s / TILE).floor() as i64)
            })
            .collect();
        let occupied = map.config().sensor.occupied_threshold;
        let half = (s / 2.0) as f32;
        for (tx, ty) in tiles {
            let (x0, y0) = (tx as f64 * TILE, ty as f64 * TILE);
            let aabb = plantnav::voxel_map::Aabb::new(
                nalgebra::Point3::new(x0, y0, -1.0),
                nalgebra::Point3::new(x0 + TILE - 1e-9, y0 + TILE - 1e-9, 3.0),
            );
            let Ok(voxels) = map.voxels_in_aabb(&aabb) else { continue };
            let (mut centres, mut colours) = (Vec::new(), Vec::new());
            for (key, v) in voxels.into_iter().filter(|(_, v)| v.occupancy() > occupied) {
                let c = map.centre_of(key);
                centres.push([c.x as f32, c.y as f32, c.z as f32]);
                let [r, g, b] = if v.contact() { CONTACT_COLOUR } else { CLASS_COLOURS[v.class() as usize] };
                colours.push(rerun::Color::from_rgb(r, g, b));
            }
            let boxes = rerun::Boxes3D::from_centers_and_half_sizes(centres.clone(), vec![[half; 3]; centres.len()])
                .with_colors(colours);
            let r = self.rec.log(format!("world/voxels/{tx}_{ty}"), &boxes);
            self.report(r);
        }
    }

    fn costmap(&mut self, costmap: &Costmap2D) {
        let g = costmap.geometry();
        let rgb = costmap.to_rgb();
        let image = rerun::Image::from_rgb24(rgb, [g.width, g.height]);
        let r = self.rec.log("costmap", &image);
        self.report(r);
        // In 3D: one quad at floor level, textured with the same picture.
        let (x0, y0) = (g.origin_x as f32, g.origin_y as f32);
        let (x1, y1) =
            (x0 + (f64::from(g.width) * g.resolution) as f32, y0 + (f64::from(g.height) * g.resolution) as f32);
        let quad = rerun::Mesh3D::new([[x0, y0, 0.005], [x1, y0, 0.005], [x1, y1, 0.005], [x0, y1, 0.005]])
            .with_triangle_indices([[0, 1, 2], [0, 2, 3]])
            .with_vertex_texcoords([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
            .with_albedo_texture_image(image);
        let r = self.rec.log("world/costmap", &quad);
        self.report(r);
    }

    fn robot(&mut self, t_map_base: &nalgebra::Isometry3<f64>, footprint: [f64; 2]) {
        let pose = rerun::Transform3D::from_translation_rotation(translation(t_map_base), quat(&t_map_base.rotation));
        let r = self.rec.log("world/robot", &pose);
        self.report(r);
        let body = rerun::Boxes3D::from_centers_and_half_sizes(
            [[0.0, 0.0, 0.15]],
            [[footprint[0] as f32 / 2.0, footprint[1] as f32 / 2.0, 0.15]],
        )
        .with_colors([rerun::Color::from_rgb(255, 140, 0)]);
        let r = self.rec.log("world/robot/footprint", &body);
        self.report(r);
    }

    fn path(&mut self, waypoints: &[(f64, f64)]) {
        let strip: Vec<[f32; 3]> = waypoints.iter().map(|w| [w.0 as f32, w.1 as f32, 0.02]).collect();
        let r = self
            .rec
            .log("world/path", &rerun::LineStrips3D::new([strip]).with_colors([rerun::Color::from_rgb(30, 60, 255)]));
        self.report(r);
    }

    fn event(&mut self, level: EventLevel, text: &str) {
        let level = match level {
            EventLevel::Info => rerun::TextLogLevel::INFO,
            EventLevel::Warning => rerun::TextLogLevel::WARN,
        };
        let r = self.rec.log("events", &rerun::TextLog::new(text).with_level(level));
        self.report(r);
    }

    fn timing(&mut self, stage: &str, ms: f64) {
        let r = self.rec.log(format!("timings/{stage}"), &rerun::Scalars::single(ms));
        self.report(r);
    }
}
