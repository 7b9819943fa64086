//! nav2 map_server files: a YAML description and a PGM (or PNG) image.
//!
//! Loading follows nav2's `map_io`: a pixel's shade `s = v / 255` becomes an
//! occupancy `occ = 1 − s` (or `s` with `negate: 1`); in `trinary` mode
//! `occ > occupied_thresh` → 100, `occ < free_thresh` → 0, else −1; in
//! `scale` mode the values between the thresholds scale linearly to 0..100;
//! in `raw` mode the pixel value is the occupancy (above 100 → −1).
//! Saving follows `map_saver` in trinary mode: occupied → 0 (black),
//! free → 254, unknown → 205. The YAML written says `free_thresh: 0.196`
//! (ROS 1's value) although cells are classified free up to 25 %: nav2's
//! default of 0.25 would read its own unknown grey 205 (occ = 0.196) back as
//! free.

use std::path::{Path, PathBuf};

use image::codecs::pnm::{PnmEncoder, PnmSubtype, SampleEncoding};
use image::{ExtendedColorType, ImageEncoder};
use serde::{Deserialize, Serialize};

use super::{CostmapGeometry, OccupancyGridData};
use crate::atomic_file::write_atomically;

/// What went wrong reading or writing a map_server file.
#[derive(Debug, thiserror::Error)]
pub enum MapIoError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The YAML is malformed or has unknown or missing fields.
    #[error("{path}: {message}")]
    Yaml {
        /// The file.
        path: PathBuf,
        /// The parser's message (names the field).
        message: String,
    },
    /// A field has a value nav2 would refuse.
    #[error("{path}: field `{field}`: {message}")]
    BadField {
        /// The file.
        path: PathBuf,
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The image could not be decoded or encoded.
    #[error("{path}: {message}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// The decoder's message.
        message: String,
    },
    /// The geometry in the file is unusable.
    #[error("{path}: {message}")]
    Geometry {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// How pixel shades map to occupancy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum MapMode {
    /// Occupied, free or unknown.
    #[default]
    Trinary,
    /// Linear between the thresholds.
    Scale,
    /// The pixel value is the occupancy.
    Raw,
}

/// The map_server YAML (nav2 field names).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapServerYaml {
    /// Image file, relative to the YAML's folder or absolute.
    pub image: String,
    /// Metres per pixel.
    pub resolution: f64,
    /// Lower-left pixel's corner `[x, y, yaw]` in the map frame; yaw must be 0.
    pub origin: [f64; 3],
    /// 1 inverts the shade (white = occupied).
    #[serde(default)]
    pub negate: i32,
    /// Occupancy above this is occupied.
    pub occupied_thresh: f64,
    /// Occupancy below this is free.
    pub free_thresh: f64,
    /// Interpretation of shades.
    #[serde(default)]
    pub mode: MapMode,
}

fn bad(path: &Path, field: &'static str, message: String) -> MapIoError {
    MapIoError::BadField { path: path.to_owned(), field, message }
}

/// Loads a map_server YAML and its image into occupancy data.
pub fn load_map_server(yaml_path: &Path) -> Result<OccupancyGridData, MapIoError> {
    let text =
        crate::input_file::read_text(yaml_path).map_err(|source| MapIoError::Io { path: yaml_path.into(), source })?;
    let y: MapServerYaml = serde_norway::from_str(&text).map_err(|e| MapIoError::Yaml {
        path: yaml_path.into(),
        message: crate::input_file::short_message(&e.to_string()),
    })?;
    if !(0.0..=1.0).contains(&y.free_thresh)
        || !(0.0..=1.0).contains(&y.occupied_thresh)
        || y.free_thresh > y.occupied_thresh
    {
        return Err(bad(
            yaml_path,
            "free_thresh",
            format!("need 0 <= free_thresh ({}) <= occupied_thresh ({}) <= 1", y.free_thresh, y.occupied_thresh),
        ));
    }
    if y.origin[2] != 0.0 {
        return Err(bad(
            yaml_path,
            "origin",
            format!("yaw {} is not supported: rotate the image instead", y.origin[2]),
        ));
    }
    if !matches!(y.negate, 0 | 1) {
        return Err(bad(yaml_path, "negate", format!("{} must be 0 or 1", y.negate)));
    }
    let image_path = yaml_path.parent().unwrap_or(Path::new(".")).join(&y.image);
    crate::input_file::check_regular(&image_path)
        .map_err(|e| MapIoError::Image { path: image_path.clone(), message: e.to_string() })?;
    let img = image::open(&image_path)
        .map_err(|e| MapIoError::Image { path: image_path.clone(), message: e.to_string() })?
        .to_luma8();
    let (w, h) = img.dimensions();
    let geometry = CostmapGeometry::new(y.origin[0], y.origin[1], y.resolution, w, h)
        .map_err(|e| MapIoError::Geometry { path: yaml_path.into(), message: e.to_string() })?;
    let mut data = vec![-1i8; geometry.len()];
    for (col, row, px) in img.enumerate_pixels() {
        let shade = f64::from(px.0[0]) / 255.0;
        let occ = if y.negate == 1 { shade } else { 1.0 - shade };
        let value = match y.mode {
            MapMode::Raw if px.0[0] <= 100 => px.0[0] as i8,
            MapMode::Raw => -1,
            _ if occ > y.occupied_thresh => 100,
            _ if occ < y.free_thresh => 0,
            MapMode::Scale => ((occ - y.free_thresh) / (y.occupied_thresh - y.free_thresh) * 100.0).round() as i8,
            MapMode::Trinary => -1,
        };
        // The image's top row is the map's highest y.
        data[geometry.index(col, h - 1 - row)] = value;
    }
    Ok(OccupancyGridData { geometry, data })
}

/// Saves occupancy data as a map_server pair in trinary mode, like nav2's
/// `map_saver` with `free_thresh` 0.25 and `occupied_thresh` 0.65 (see the
/// module docs for the threshold written). Writes `<stem>.pgm` beside
/// `yaml_path`, each file atomically.
pub fn save_map_server(grid: &OccupancyGridData, yaml_path: &Path) -> Result<(), MapIoError> {
    const FREE_THRESH: f64 = 0.25;
    const OCCUPIED_THRESH: f64 = 0.65;
    // Just below 50/255, so grey 205 loads as unknown.
    const FREE_THRESH_WRITTEN: f64 = 0.196;
    let g = &grid.geometry;
    if grid.data.len() != g.len() {
        return Err(MapIoError::Geometry {
            path: yaml_path.into(),
            message: format!("grid holds {} cells but its geometry says {}x{}", grid.data.len(), g.width, g.height),
        });
    }
    let stem = yaml_path.file_stem().and_then(|s| s.to_str()).ok_or_else(|| MapIoError::Geometry {
        path: yaml_path.into(),
        message: "the YAML path has no usable file name".into(),
    })?;
    let image_name = format!("{stem}.pgm");
    let image_path = yaml_path.with_file_name(&image_name);
    let mut pixels = vec![205u8; g.len()];
    for j in 0..g.height {
        for i in 0..g.width {
            let v = grid.data[g.index(i, j)];
            let px = if !(0..=100).contains(&v) {
                205
            } else if f64::from(v) <= FREE_THRESH * 100.0 {
                254
            } else if f64::from(v) >= OCCUPIED_THRESH * 100.0 {
                0
            } else {
                205
            };
            pixels[(g.height - 1 - j) as usize * g.width as usize + i as usize] = px;
        }
    }
    let mut pgm = Vec::new();
    PnmEncoder::new(&mut pgm)
        .with_subtype(PnmSubtype::Graymap(SampleEncoding::Binary))
        .write_image(&pixels, g.width, g.height, ExtendedColorType::L8)
        .map_err(|e| MapIoError::Image { path: image_path.clone(), message: e.to_string() })?;
    write_atomically(&image_path, &pgm).map_err(|source| MapIoError::Io { path: image_path.clone(), source })?;
    let yaml = MapServerYaml {
        image: image_name,
        resolution: g.resolution,
        origin: [g.origin_x, g.origin_y, 0.0],
        negate: 0,
        occupied_thresh: OCCUPIED_THRESH,
        free_thresh: FREE_THRESH_WRITTEN,
        mode: MapMode::Trinary,
    };
    let text = serde_norway::to_string(&yaml)
        .map_err(|e| MapIoError::Yaml { path: yaml_path.into(), message: e.to_string() })?;
    write_atomically(yaml_path, text.as_bytes()).map_err(|source| MapIoError::Io { path: yaml_path.into(), source })
}
