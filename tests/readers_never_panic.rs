//! Property tests of the readers of files a user hands genflow: `.npy` and
//! `.npz` arrays, a dataset's `manifest.json`, an `--init` YAML and a
//! config. Each starts from a valid file, damages it (bytes changed,
//! inserted, cut off) and reads it: an error is fine, a panic is not.
//! Bounded to a thousand cases per reader (300 for `--init`), a few seconds
//! in all.

use genflow::config::{parse_yaml, Config};
use genflow::data::Manifest;
use genflow::env::Env;
use genflow::io::{read_npy_f64, write_npy_f64, Npz, NpzReader};
use genflow::robots::RobotKind;
use genflow::tasks::Init;
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

fn scratch() -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!("genflow-fuzz-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed)));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// One way to damage a file.
#[derive(Clone, Debug)]
enum Edit {
    Set(usize, u8),
    Insert(usize, u8),
    Remove(usize),
    CutTo(usize),
}

/// Bytes that matter to the formats: JSON/YAML punctuation, digits, quotes,
/// numpy header characters, and anything at all.
fn byte() -> impl Strategy<Value = u8> {
    prop_oneof![
        prop::sample::select(b"{}[]:,-'\" \n\t.0123456789eE+TrueFalsenull~&*!|>#".to_vec()),
        any::<u8>(),
    ]
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let edit = prop_oneof![
        (any::<usize>(), byte()).prop_map(|(i, b)| Edit::Set(i, b)),
        (any::<usize>(), byte()).prop_map(|(i, b)| Edit::Insert(i, b)),
        any::<usize>().prop_map(Edit::Remove),
        any::<usize>().prop_map(Edit::CutTo),
    ];
    prop::collection::vec(edit, 1..6)
}

fn damage(mut bytes: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        let n = bytes.len().max(1);
        match *e {
            Edit::Set(i, b) if !bytes.is_empty() => bytes[i % n] = b,
            Edit::Insert(i, b) => bytes.insert(i % (bytes.len() + 1), b),
            Edit::Remove(i) if !bytes.is_empty() => {
                bytes.remove(i % n);
            }
            Edit::CutTo(i) => bytes.truncate(i % n),
            _ => {}
        }
    }
    bytes
}

fn valid_npy(dir: &Path) -> Vec<u8> {
    let p = dir.join("valid.npy");
    write_npy_f64(&p, &[3, 4], &(0..12).map(|i| i as f64 * 0.25).collect::<Vec<_>>()).unwrap();
    std::fs::read(p).unwrap()
}

fn valid_npz(dir: &Path) -> Vec<u8> {
    let p = dir.join("valid.npz");
    let mut z = Npz::new();
    z.f64("a", &[2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).u8("b", &[4], vec![1, 2, 3, 4]).bool("c", &[2], vec![true, false]);
    z.save(&p).unwrap();
    std::fs::read(p).unwrap()
}

/// A dataset manifest as `collect` writes it, with one episode.
const MANIFEST: &str = r#"{
  "format_version": FORMAT,
  "generator": "genflow",
  "tasks": ["pick-n-place"],
  "robots": ["sphere"],
  "counts": {"pick-n-place/sphere": [1, 0]},
  "size": 64, "t": 4, "h": 8, "w": 8, "points": 128, "seed": 0,
  "cameras": [],
  "config": {},
  "episodes": []
}"#;

const INIT: &str = "positions:\n  mug: [0.6, -0.05, 0.05]\n  plate: [0.5, 0.28, 0.01]\n";

/// A fixed seed, so that a failure repeats on every machine (set
/// `PROPTEST_CASES` higher for a longer search).
fn cases(n: u32) -> ProptestConfig {
    let n = std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(n);
    ProptestConfig { cases: n, failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(0x6e_f10_5eed), ..ProptestConfig::default() }
}

proptest! {
    #![proptest_config(cases(1000))]

    #[test]
    fn damaged_npy_files_are_errors_not_panics(e in edits()) {
        let dir = scratch();
        let p = dir.join("x.npy");
        std::fs::write(&p, damage(valid_npy(&dir), &e)).unwrap();
        let _ = read_npy_f64(&p);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn damaged_npz_files_are_errors_not_panics(e in edits()) {
        let dir = scratch();
        let p = dir.join("x.npz");
        std::fs::write(&p, damage(valid_npz(&dir), &e)).unwrap();
        if let Ok(mut r) = NpzReader::open(&p) {
            for name in r.names() {
                let _ = r.f64(&name);
            }
            let _ = r.f64_shaped("a", &[2, 3]);
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn damaged_manifests_are_errors_not_panics(e in edits()) {
        let dir = scratch();
        let text = MANIFEST.replace("FORMAT", &genflow::data::FORMAT_VERSION.to_string());
        std::fs::write(dir.join("manifest.json"), damage(text.into_bytes(), &e)).unwrap();
        let _ = Manifest::load(&dir);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn damaged_configs_are_errors_not_panics(e in edits()) {
        let dir = scratch();
        let p = dir.join("config.yaml");
        std::fs::write(&p, damage(genflow::config::QUICKSTART.as_bytes().to_vec(), &e)).unwrap();
        let _ = Config::load(Some(&p));
        std::fs::remove_dir_all(&dir).ok();
    }
}

proptest! {
    #![proptest_config(cases(300))]

    /// An `--init` file is parsed and, where it parses, applied to a real
    /// environment (positions of any size, NaN included).
    #[test]
    fn damaged_init_files_are_errors_not_panics(e in edits()) {
        let text = String::from_utf8_lossy(&damage(INIT.as_bytes().to_vec(), &e)).into_owned();
        if let Ok(init) = parse_yaml::<Init>(&text, "init.yaml") {
            let mut env = Env::new("pick-n-place", RobotKind::Sphere).unwrap();
            let _ = env.reset_to(&init);
        }
    }
}

/// The valid files the properties start from do read back, so the
/// properties damage real files and not ones that fail from the start.
#[test]
fn the_undamaged_files_read() {
    let dir = scratch();
    let npy = dir.join("ok.npy");
    std::fs::write(&npy, valid_npy(&dir)).unwrap();
    assert_eq!(read_npy_f64(&npy).unwrap().1, vec![3, 4]);
    let npz = dir.join("ok.npz");
    std::fs::write(&npz, valid_npz(&dir)).unwrap();
    assert_eq!(NpzReader::open(&npz).unwrap().f64("a").unwrap().1, vec![2, 3]);
    std::fs::write(dir.join("manifest.json"), MANIFEST.replace("FORMAT", &genflow::data::FORMAT_VERSION.to_string())).unwrap();
    Manifest::load(&dir).unwrap();
    let init: Init = parse_yaml(INIT, "init.yaml").unwrap();
    Env::new("pick-n-place", RobotKind::Sphere).unwrap().reset_to(&init).unwrap();
    std::fs::remove_dir_all(&dir).ok();
}
