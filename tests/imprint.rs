//! Rust WI-MAP and WI-RAP against the NumPy reference
//! (`training/imprint_reference.py`) on the same features, within 1e-6.

use plantnav::imprint::{ImprintMethod, ImprintPair, imprint, masked_average, robust_average};
use plantnav::scene_model::FeatureMap;

#[derive(serde::Deserialize)]
struct Pair {
    features: Vec<f32>,
    mask: Vec<f32>,
}

#[derive(serde::Deserialize)]
struct Golden {
    width: u32,
    height: u32,
    dim: usize,
    pairs: Vec<Pair>,
    map: Vec<f64>,
    rap: Vec<f64>,
    map_unnormalised: Vec<f64>,
    rap_unnormalised: Vec<f64>,
}

fn close(a: impl IntoIterator<Item = f64>, b: &[f64], what: &str) {
    for (i, (x, y)) in a.into_iter().zip(b).enumerate() {
        assert!((x - y).abs() <= 1e-6, "{what}[{i}]: rust {x} numpy {y}");
    }
}

#[test]
fn map_and_rap_equal_numpy() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/imprint_golden.json")).unwrap();
    let g: Golden = serde_json::from_str(&text).unwrap();
    let maps: Vec<FeatureMap> =
        g.pairs.iter().map(|p| FeatureMap::new(g.width, g.height, g.dim, p.features.clone()).unwrap()).collect();
    let pairs: Vec<ImprintPair> =
        maps.iter().zip(&g.pairs).map(|(f, p)| ImprintPair { features: f, mask: &p.mask }).collect();
    assert_eq!(pairs.len(), 5);
    close(masked_average(&pairs).unwrap(), &g.map_unnormalised, "x_MAP");
    close(robust_average(&pairs).unwrap(), &g.rap_unnormalised, "x_RAP");
    close(imprint(ImprintMethod::Map, &pairs).unwrap().into_iter().map(f64::from), &g.map, "w_MAP");
    close(imprint(ImprintMethod::Rap, &pairs).unwrap().into_iter().map(f64::from), &g.rap, "w_RAP");
}
