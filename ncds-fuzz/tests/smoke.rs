//! The fuzz targets on the stable toolchain: every committed corpus input,
//! then deterministic mutations of them (bit flips, byte values,
//! insertions, deletions, truncations, splices), a fixed count per target.
//! A panic fails the test with the input in hex and a copy in
//! `target/fuzz-smoke/`, to be committed to the corpus as a regression.
//! `scripts/fuzz.sh` runs the same targets under libFuzzer for longer.

use std::path::{Path, PathBuf};

/// Mutated inputs per target: 16 s for all ten targets on the reference
/// host's two cores (`cargo test --release -p ncds-fuzz`).
const MUTATIONS: usize = 100_000;

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        // SplitMix64.
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn mutate(rng: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
    let mut x = input.to_vec();
    for _ in 0..1 + rng.below(4) {
        match rng.below(7) {
            0 if !x.is_empty() => {
                let i = rng.below(x.len());
                x[i] ^= 1 << rng.below(8);
            }
            1 if !x.is_empty() => {
                let i = rng.below(x.len());
                x[i] = [0, 1, 0x7f, 0x80, 0xff, rng.next() as u8][rng.below(6)];
            }
            2 => {
                let i = rng.below(x.len() + 1);
                x.insert(i, rng.next() as u8);
            }
            3 if !x.is_empty() => {
                let i = rng.below(x.len());
                let n = 1 + rng.below(8).min(x.len() - i - 1);
                x.drain(i..i + n);
            }
            4 => x.truncate(rng.below(x.len() + 1)),
            5 if !other.is_empty() => {
                let (a, b) = (rng.below(x.len() + 1), rng.below(other.len()));
                let n = 1 + rng.below(other.len() - b);
                x.splice(a..a, other[b..b + n].iter().copied());
            }
            _ if x.len() >= 4 => {
                // A little-endian u32 field set to an edge value.
                let i = rng.below(x.len() - 3);
                let v: u32 = [0, 1, u32::MAX, 0x7fff_ffff, 64, 65, 512, 513][rng.below(8)];
                x[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
            _ => {}
        }
    }
    x
}

fn corpus(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let bytes = std::fs::read(&p).unwrap();
            (p, bytes)
        })
        .collect()
}

fn run_guarded(target: &str, f: fn(&[u8]), input: &[u8], what: &str) {
    if std::panic::catch_unwind(|| f(input)).is_err() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/fuzz-smoke");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{target}-crash"));
        std::fs::write(&path, input).unwrap();
        let hex: String = input.iter().map(|b| format!("{b:02x}")).collect();
        panic!(
            "{target} panicked on {what}: {hex} (saved in {})",
            path.display()
        );
    }
}

fn smoke(target: &str) {
    smoke_n(target, MUTATIONS);
}

/// [`smoke`] with `mutations` mutated inputs.
fn smoke_n(target: &str, mutations: usize) {
    let f = ncds_fuzz::TARGETS
        .iter()
        .find(|(name, _)| *name == target)
        .unwrap_or_else(|| panic!("no target {target}"))
        .1;
    let seeds = corpus(target);
    assert!(!seeds.is_empty(), "corpus/{target} is empty");
    for (path, bytes) in &seeds {
        run_guarded(target, f, bytes, &path.display().to_string());
    }
    let mut rng = Rng(0x5eed ^ target.len() as u64);
    for n in 0..mutations {
        let a = &seeds[rng.below(seeds.len())].1;
        let b = &seeds[rng.below(seeds.len())].1;
        let input = mutate(&mut rng, a, b);
        run_guarded(target, f, &input, &format!("mutation {n}"));
    }
}

#[test]
fn blob() {
    smoke("blob");
}

#[test]
fn can_frames() {
    smoke("can_frames");
}

#[test]
fn can_frames_pose() {
    smoke("can_frames_pose");
}

#[test]
fn can_bus() {
    smoke("can_bus");
}

/// The `can_bus` seeds reach what they are named for, so the mutations
/// start from a loop that answers, holds, drops and counts.
#[test]
fn can_bus_seeds_drive_the_loop_through_their_faults() {
    let seed = |name: &str| {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("corpus/can_bus")
            .join(name);
        ncds_fuzz::drive_loop(&std::fs::read(path).unwrap())
    };
    let (r, v) = seed("states");
    assert_eq!(
        (v, r.counters.tx_dropped, r.counters.rx_errors),
        (6 * 2, 0, 0)
    );
    let (r, v) = seed("outage");
    assert!(
        r.counters.tx_dropped > 0 && r.counters.stale_input >= 1,
        "{r:?}"
    );
    assert_eq!(v, 2 * 2, "the states before and after the outage answered");
    let (r, v) = seed("busy");
    assert!(
        r.counters.tx_dropped >= 3 && r.counters.deadline_misses >= 3,
        "{r:?}"
    );
    // States 0 and 4, and the hold answer of the input timeout that the
    // busy periods' waits let expire before state 4.
    assert_eq!(v, 3 * 2);
    let (r, _) = seed("errors");
    assert_eq!(r.counters.rx_errors, 3 + 2 + 3);
    let (r, _) = seed("commands");
    assert!(r.heartbeat > 0 && r.model_id != 0, "{r:?}");
}

#[test]
fn can_codec() {
    smoke("can_codec");
}

#[test]
fn trace() {
    smoke("trace");
}

#[test]
fn csv_points() {
    smoke("csv_points");
}

#[test]
fn csv_demos() {
    smoke("csv_demos");
}

#[test]
fn every_target_has_a_smoke_test_and_a_libfuzzer_binary() {
    let fuzz = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let manifest = std::fs::read_to_string(fuzz.join("Cargo.toml")).unwrap();
    let this = std::fs::read_to_string(file!()).unwrap_or_default();
    for (name, _) in ncds_fuzz::TARGETS {
        assert!(
            fuzz.join("fuzz_targets")
                .join(format!("{name}.rs"))
                .is_file(),
            "{name}"
        );
        assert!(
            manifest.contains(&format!("name = \"{name}\"")),
            "{name} in fuzz/Cargo.toml"
        );
        assert!(
            this.is_empty()
                || this.contains(&format!("smoke(\"{name}\")"))
                || this.contains(&format!("smoke_n(\"{name}\",")),
            "{name}"
        );
    }
}

#[test]
fn csv_obstacles() {
    smoke("csv_obstacles");
}

/// A quarter of the mutations: each valid one evaluates a model up to
/// 64-D at several points (7 s on the reference host).
#[test]
fn blob_fields() {
    smoke_n("blob_fields", MUTATIONS / 4);
}

/// Each committed blob seed is a `blob_fields` seed too, as `header ‖ 0 ‖
/// payload`, and comes back byte for byte, so the mutations start from
/// the models the other targets run; the edge seeds are valid headers.
#[test]
fn blob_fields_seeds_give_the_committed_blobs_back() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus");
    let blobs = corpus("blob");
    assert!(blobs.len() >= 8);
    for (path, blob) in &blobs {
        let name = path.file_stem().unwrap();
        let seed = std::fs::read(dir.join("blob_fields").join(name)).unwrap();
        let (image, valid, finite) = ncds_fuzz::blob_from_fields(&seed).unwrap();
        assert!(valid && finite, "{name:?}");
        assert_eq!(&image, blob, "{name:?}");
    }
    let edges: Vec<_> = corpus("blob_fields")
        .into_iter()
        .filter(|(p, _)| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("edge-")
        })
        .collect();
    assert_eq!(edges.len(), 4);
    for (path, seed) in &edges {
        let (_, valid, finite) = ncds_fuzz::blob_from_fields(seed).unwrap();
        assert!(valid && finite, "{}", path.display());
    }
}
