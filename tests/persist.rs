//! Saved voxel maps: a round trip gives the same map (and the same map
//! after more fusion), a damaged file is an error that names what is
//! wrong, a failed save keeps the old file, and the OctoMap export reads
//! back in OctoMap (through `pyoctomap`) with the same occupied set.

use std::path::Path;
use std::process::Command;

use nalgebra::{Isometry3, Point3};
use plantnav::camera::PinholeIntrinsics;
use plantnav::frame::Frame;
use plantnav::synthetic::{aisle_camera_pose, aisle_scene};
use plantnav::voxel_map::{MapFileError, VoxelMap, VoxelMapConfig};

fn frames() -> Vec<Frame> {
    let k = PinholeIntrinsics::from_fov(87f64.to_radians(), 160, 120).unwrap();
    (0..6)
        .map(|i| {
            let pose = Isometry3::translation(0.15 * f64::from(i), 0.0, 0.0) * aisle_camera_pose();
            aisle_scene().render(&k, &pose, 4, 0.85, f64::from(i) / 30.0).unwrap()
        })
        .collect()
}

fn mapped(frames: &[Frame]) -> VoxelMap {
    let mut map = VoxelMap::new(VoxelMapConfig::default()).unwrap();
    for f in frames {
        map.integrate(f).unwrap();
    }
    // Some voxels with every optional stamp set.
    map.mark_interacted(&Point3::new(1.5, 0.0, 0.3), 0.3).unwrap();
    map
}

fn sorted(map: &VoxelMap) -> Vec<(plantnav::voxel_map::VoxelKey, plantnav::voxel_map::Voxel)> {
    let mut v: Vec<_> = map.iter().map(|(k, v)| (k, v.clone())).collect();
    v.sort_by_key(|e| e.0);
    v
}

#[test]
fn a_saved_map_loads_as_the_same_map_and_fuses_on_the_same() {
    let frames = frames();
    let (first, last) = frames.split_at(4);
    let mut map = mapped(first);
    assert!(map.len() > 1000 && map.iter().any(|(_, v)| v.interacted()));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("map.pnvm");
    map.save(&path).unwrap();
    let mut loaded = VoxelMap::load(&path).unwrap();
    assert_eq!(loaded.config(), map.config());
    assert_eq!(sorted(&loaded), sorted(&map));
    // The loaded map's indexes (blocks, person-only voxels) work as the
    // original's: more frames give the same map.
    for f in last {
        assert_eq!(loaded.integrate(f).unwrap(), map.integrate(f).unwrap());
    }
    assert_eq!(sorted(&loaded), sorted(&map));
    // Saving is deterministic.
    let again = dir.path().join("again.pnvm");
    map.save(&again).unwrap();
    loaded.save(&path).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), std::fs::read(&again).unwrap());
    let empty = VoxelMap::new(VoxelMapConfig::default()).unwrap();
    empty.save(&path).unwrap();
    assert!(VoxelMap::load(&path).unwrap().is_empty());
}

/// The error of loading `bytes` as a map.
fn load_error(dir: &Path, bytes: &[u8]) -> String {
    let path = dir.join("bad.pnvm");
    std::fs::write(&path, bytes).unwrap();
    let e = VoxelMap::load(&path).expect_err("a damaged file must not load");
    assert!(matches!(e, MapFileError::Format { .. }), "{e:?}");
    e.to_string()
}

#[test]
fn a_damaged_map_is_an_error_that_names_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("map.pnvm");
    mapped(&frames()[..2]).save(&path).unwrap();
    let good = std::fs::read(&path).unwrap();
    let header_end = {
        let mut newlines = good.iter().enumerate().filter(|(_, b)| **b == b'\n');
        newlines.nth(3).unwrap().0 + 1
    };
    let e = load_error(dir.path(), b"P5\n160 120\n255\n");
    assert!(e.contains("not \"plantnav voxel map 3\""), "{e}");
    // A version 2 file (the same records, written before contacts) still loads.
    let mut v2 = good.clone();
    v2[..20].copy_from_slice(b"plantnav voxel map 2");
    let path_v2 = dir.path().join("v2.pnvm");
    std::fs::write(&path_v2, &v2).unwrap();
    assert_eq!(sorted(&VoxelMap::load(&path_v2).unwrap()), sorted(&VoxelMap::load(&path).unwrap()));
    let e = load_error(dir.path(), &good[..good.len() - 5]);
    assert!(e.contains("bytes of records"), "truncated: {e}");
    let mut bad = good.clone();
    bad.splice(header_end - 2..header_end - 1, b"99999999999".iter().copied());
    let e = load_error(dir.path(), &bad);
    assert!(e.contains("exceeds"), "huge count: {e}");
    // The first record's occupancy log-odds (key 12 bytes, classes 4, traversability 2).
    let mut bad = good.clone();
    bad[header_end + 18..header_end + 20].copy_from_slice(&i16::MAX.to_le_bytes());
    let e = load_error(dir.path(), &bad);
    assert!(e.contains("voxel 0") && e.contains("occupancy"), "{e}");
    let mut bad = good.clone();
    bad[header_end + 23] = 0xff;
    let e = load_error(dir.path(), &bad);
    assert!(e.contains("voxel 0") && e.contains("flags"), "{e}");
    // The second record a copy of the first.
    let mut bad = good.clone();
    let first = bad[header_end..header_end + 36].to_vec();
    bad[header_end + 36..header_end + 72].copy_from_slice(&first);
    let e = load_error(dir.path(), &bad);
    assert!(e.contains("voxel 1") && e.contains("twice"), "{e}");
    let epoch_line = good.iter().enumerate().filter(|(_, b)| **b == b'\n').nth(1).unwrap().0 + 1;
    let mut bad = good[..epoch_line].to_vec();
    bad.extend_from_slice(b"NaN");
    bad.extend_from_slice(&good[good[epoch_line..].iter().position(|&b| b == b'\n').unwrap() + epoch_line..]);
    let e = load_error(dir.path(), &bad);
    assert!(e.contains("epoch"), "{e}");
    let text = String::from_utf8_lossy(&good[..header_end]).replace("\"voxel_size\":0.05", "\"voxel_size\":-1.0");
    let e = load_error(dir.path(), &[text.as_bytes(), &good[header_end..]].concat());
    assert!(e.contains("configuration") && e.contains("voxel_size"), "{e}");
    // A folder is named as such.
    let e = VoxelMap::load(dir.path()).err().unwrap().to_string();
    assert!(e.contains("folder"), "{e}");
    // A save that cannot be written fails and leaves the good file as it was.
    std::fs::write(&path, &good).unwrap();
    let blocked = dir.path().join("no such folder").join("map.pnvm");
    assert!(mapped(&frames()[..1]).save(&blocked).is_err());
    assert_eq!(std::fs::read(&path).unwrap(), good);
}

/// A version 1 record: key, then classes, traversability and occupancy as
/// f32, hits and person hits as u32, and four f64 stamps.
fn v1_record(key: [i32; 3], logs: [f32; 5], hits: [u32; 2], stamps: [f64; 4]) -> Vec<u8> {
    let mut r = Vec::new();
    key.iter().for_each(|v| r.extend_from_slice(&v.to_le_bytes()));
    logs.iter().for_each(|v| r.extend_from_slice(&v.to_le_bytes()));
    hits.iter().for_each(|v| r.extend_from_slice(&v.to_le_bytes()));
    stamps.iter().for_each(|v| r.extend_from_slice(&v.to_le_bytes()));
    r
}

#[test]
fn a_version_1_map_still_loads() {
    let config = serde_json::to_string(&VoxelMapConfig::default()).unwrap();
    let mut bytes = format!("plantnav voxel map 1\n{config}\n2\n").into_bytes();
    // An object voxel a touch marked, and one only a person returned from.
    let t0 = 1.7e9;
    bytes.extend(v1_record([1, 2, 3], [-4.0, 0.0, -2.5, -1.0, 2.0], [9, 0], [t0 + 2.0, t0, t0 + 1.0, f64::NAN]));
    bytes.extend(v1_record([-5, 0, 1], [0.0, 0.0, 0.0, 0.0, 0.4], [2, 2], [t0 + 3.0, t0 + 2.5, f64::NAN, t0 + 3.0]));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("v1.pnvm");
    std::fs::write(&path, &bytes).unwrap();
    let map = VoxelMap::load(&path).unwrap();
    assert_eq!(map.len(), 2);
    let a = map.get(plantnav::voxel_map::VoxelKey::new(1, 2, 3)).unwrap();
    assert_eq!(a.class(), plantnav::frame::SemanticClass::ArtificialObject);
    assert!((a.occupancy() - plantnav::voxel_map::sigmoid(2.0)).abs() < 1e-3);
    assert!((a.traversability() - plantnav::voxel_map::sigmoid(-1.0)).abs() < 1e-3);
    assert!(a.interacted() && a.hits() == 9 && !a.shows_person(1.0));
    assert!((map.seconds(a.created()) - t0).abs() < 1e-3 && (map.seconds(a.last_update()) - t0 - 2.0).abs() < 1e-3);
    let b = map.get(plantnav::voxel_map::VoxelKey::new(-5, 0, 1)).unwrap();
    assert!(b.only_person() && b.shows_person(0.0) && !b.interacted());
    assert!((map.seconds(b.person_seen().unwrap()) - t0 - 3.0).abs() < 1e-3);
    // And saves as version 3 with the same voxels.
    let again = dir.path().join("v3.pnvm");
    map.save(&again).unwrap();
    assert!(std::fs::read(&again).unwrap().starts_with(b"plantnav voxel map 3\n"));
    assert_eq!(sorted(&VoxelMap::load(&again).unwrap()), sorted(&map));
}

#[test]
fn the_octomap_export_reads_back_in_octomap_with_the_same_occupied_set() {
    let map = mapped(&frames());
    let dir = tempfile::tempdir().unwrap();
    let bt = dir.path().join("map.bt");
    map.write_octomap_bt(&bt).unwrap();
    let occupied_threshold = plantnav::voxel_map::logit(map.config().sensor.occupied_threshold) as f32;
    let mut ours: Vec<String> = map
        .iter()
        .map(|(k, v)| format!("{} {} {} {}", k.x, k.y, k.z, u8::from(v.occupancy_log_odds() >= occupied_threshold)))
        .collect();
    ours.sort();
    assert!(ours.iter().any(|l| l.ends_with(" 1")) && ours.iter().any(|l| l.ends_with(" 0")), "both kinds of leaf");
    // OctoMap's own reader, through pyoctomap (installed by `cargo xtask
    // setup` into the Python that `cargo xtask test` names).
    let Some(python) = std::env::var_os("PLANTNAV_PYTHON") else {
        eprintln!("PLANTNAV_PYTHON is not set (run `cargo xtask test`): OctoMap's reader skipped");
        return;
    };
    let script = r#"
import sys, math, pyoctomap
tree = pyoctomap.OcTree(0.1)
assert tree.readBinary(sys.argv[1]), "readBinary failed"
res = tree.getResolution()
for leaf in tree.begin_leafs():
    assert leaf.getDepth() == 16, leaf.getDepth()
    x, y, z = (math.floor(c / res) for c in leaf.getCoordinate())
    print(x, y, z, int(tree.isNodeOccupied(leaf)))
"#;
    let out = Command::new(python).args(["-c", script]).arg(&bt).output().expect("python runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut theirs: Vec<String> = String::from_utf8(out.stdout).unwrap().lines().map(str::to_string).collect();
    theirs.sort();
    assert_eq!(theirs.len(), ours.len());
    assert_eq!(theirs, ours);
}

#[test]
fn an_absurd_epoch_saturates_the_stamps_and_fuses_on() {
    // A saved epoch of 1e300 s and then frames stamped from 0: the epoch
    // moves by more milliseconds than an i64 holds (found by fuzzing).
    let frames = frames();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("map.pnvm");
    mapped(&frames[..2]).save(&path).unwrap();
    let text = std::fs::read(&path).unwrap();
    let lines: Vec<&[u8]> = text.splitn(4, |&b| b == b'\n').collect();
    let bytes = [lines[0], b"\n", lines[1], b"\n", b"1e300", b"\n", lines[3]].concat();
    std::fs::write(&path, bytes).unwrap();
    let mut map = VoxelMap::load(&path).unwrap();
    let before = map.len();
    for f in &frames[2..] {
        map.integrate(f).unwrap();
    }
    assert!(map.len() >= before);
    let (_, v) = map.iter().next().unwrap();
    assert!(v.created() <= map.map_stamp(frames[5].stamp));
}
