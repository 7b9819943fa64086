//! Writes a training set from randomised greenhouse scenes: per sample an
//! RGB PNG, a class-label PNG (0 plant, 1 artificial_object, 2 ground,
//! 255 nothing), a traversability PNG (0/1, 255 nothing), a variety PNG
//! (index into plantnav_sim::Variety::ALL, 255 not a plant), a part PNG
//! (index into plantnav_sim::Part::ALL, 255 ground or nothing), a 16-bit
//! depth PNG in millimetres (0 = no return), camera info JSON; and a
//! manifest. Deterministic by seed.
//!
//! `cargo run --release --example export_dataset -- --out DIR --count N --seed S`

use std::path::{Path, PathBuf};

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use plantnav_sim::dataset::{DatasetConfig, Sample};
use plantnav_sim::{Part, Variety};
use serde_json::json;

#[derive(Parser)]
#[command(about = "Export a plantnav training dataset")]
struct Args {
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Number of samples.
    #[arg(long, default_value_t = 100)]
    count: u64,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Image width.
    #[arg(long, default_value_t = 320)]
    width: u32,
    /// Image height.
    #[arg(long, default_value_t = 240)]
    height: u32,
    /// Relative frequencies of the varieties common,yellowing,flowering,shadow.
    #[arg(long, default_value = "0.85,0.05,0.05,0.05")]
    varieties: String,
}

fn save_png(path: &Path, img: image::DynamicImage) -> Result<(), String> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    plantnav::atomic_file::write_atomically(path, &bytes).map_err(|e| format!("{}: {e}", path.display()))
}

fn write_sample(dir: &Path, name: &str, s: &Sample) -> Result<serde_json::Value, String> {
    let f = &s.frame;
    let (w, h) = (f.width, f.height);
    let gray = |v: &[u8]| image::DynamicImage::ImageLuma8(image::GrayImage::from_raw(w, h, v.to_vec()).expect("sized"));
    let rgb = image::RgbImage::from_fn(w, h, |x, y| image::Rgb(f.rgb[(y * w + x) as usize]));
    save_png(&dir.join(format!("{name}_rgb.png")), image::DynamicImage::ImageRgb8(rgb))?;
    save_png(&dir.join(format!("{name}_labels.png")), gray(&f.labels))?;
    save_png(&dir.join(format!("{name}_traversable.png")), gray(&f.traversable))?;
    save_png(&dir.join(format!("{name}_variety.png")), gray(&f.variety))?;
    save_png(&dir.join(format!("{name}_part.png")), gray(&f.part))?;
    let mm: Vec<u16> =
        f.depth
            .data()
            .iter()
            .map(|&d| {
                if plantnav::camera::is_valid_depth(d) {
                    (f64::from(d) * 1000.0).round().min(65535.0) as u16
                } else {
                    0
                }
            })
            .collect();
    save_png(
        &dir.join(format!("{name}_depth.png")),
        image::DynamicImage::ImageLuma16(image::ImageBuffer::from_raw(w, h, mm).expect("sized")),
    )?;
    let k = &s.rig.intrinsics;
    let t = s.rig.t_map_camera;
    let info = json!({
        "width": w, "height": h, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
        "t_map_camera": { "translation": t.translation.vector.as_slice(), "quaternion_xyzw": t.rotation.coords.as_slice() },
    });
    let text = serde_json::to_string_pretty(&info).map_err(|e| e.to_string())?;
    plantnav::atomic_file::write_atomically(&dir.join(format!("{name}_camera.json")), text.as_bytes())
        .map_err(|e| e.to_string())?;
    let plant_pixels: Vec<usize> = (0..Variety::ALL.len())
        .map(|v| f.variety.iter().zip(&f.labels).filter(|(x, l)| **x as usize == v && **l == 0).count())
        .collect();
    Ok(json!({ "name": name, "plant_pixels_per_variety": plant_pixels }))
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let weights: Vec<f64> = match args.varieties.split(',').map(str::parse).collect::<Result<_, _>>() {
        Ok(w) => w,
        Err(e) => {
            eprintln!("error: --varieties: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    let Ok(variety_weights) = <[f64; 4]>::try_from(weights) else {
        eprintln!("error: --varieties needs four numbers");
        return std::process::ExitCode::from(2);
    };
    let config = DatasetConfig { width: args.width, height: args.height, variety_weights, ..Default::default() };
    if let Err(e) = config
        .validate()
        .map_err(|e| e.to_string())
        .and_then(|_| std::fs::create_dir_all(&args.out).map_err(|e| e.to_string()))
    {
        eprintln!("error: {e}");
        return std::process::ExitCode::from(2);
    }
    let bar = ProgressBar::new(args.count);
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} samples, {eta} left").expect("valid template"));
    let mut entries = Vec::new();
    for i in 0..args.count {
        let name = format!("{i:06}");
        let result =
            config.sample(args.seed, i).map_err(|e| e.to_string()).and_then(|s| write_sample(&args.out, &name, &s));
        match result {
            Ok(entry) => entries.push(entry),
            Err(e) => {
                eprintln!("error: sample {i}: {e}");
                return std::process::ExitCode::FAILURE;
            }
        }
        bar.inc(1);
    }
    bar.finish();
    let manifest = json!({
        "seed": args.seed,
        "count": args.count,
        "classes": ["plant", "artificial_object", "ground"],
        "varieties": Variety::ALL.iter().map(|v| v.name()).collect::<Vec<_>>(),
        "parts": Part::ALL.iter().map(|p| p.name()).collect::<Vec<_>>(),
        "variety_weights": variety_weights,
        "depth_unit": "millimetre, 0 = no return",
        "label_none": 255,
        "samples": entries,
    });
    let text = serde_json::to_string_pretty(&manifest).expect("serialisable");
    if let Err(e) = plantnav::atomic_file::write_atomically(&args.out.join("manifest.json"), text.as_bytes()) {
        eprintln!("error: manifest: {e}");
        return std::process::ExitCode::FAILURE;
    }
    println!("wrote {} samples to {}", args.count, args.out.display());
    std::process::ExitCode::SUCCESS
}
