//! The speed limit (`Header::speed_limit`), on the committed example model:
//! below it `f(x)` is untouched bit for bit, above it the velocity is
//! `f(x)` scaled to the limit along its direction, the Jacobian of the
//! limited field matches finite differences, f32 matches f64, and bad
//! limits are refused.

use crate::common;

use ncds_embedded::blob::{encode, AlignedBytes, Blob, Header};
use ncds_embedded::{BlobError, JacobianDual, Model};

const EXAMPLE: &[u8] = include_bytes!("../data/example.ncds");

fn example() -> (Header, Vec<f32>) {
    let a = AlignedBytes::new(EXAMPLE);
    let blob = Blob::parse(a.as_bytes()).expect("the example blob parses");
    (blob.header, blob.weights.to_vec())
}

/// The example with `limit`, in aligned memory.
fn with_limit(limit: Option<f32>) -> AlignedBytes {
    let (mut h, w) = example();
    h.speed_limit = limit;
    AlignedBytes::new(&encode(h, &w).unwrap())
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|c| c * c).sum::<f64>().sqrt()
}

/// Points around the example's target (5, 5): near it `f` is slow, far
/// from it fast.
fn points() -> Vec<[f32; 2]> {
    let mut out = Vec::new();
    for i in 0..9 {
        for j in 0..9 {
            out.push([5.0 + 4.0 * (i as f32 - 4.0), 5.0 + 3.0 * (j as f32 - 4.0)]);
        }
    }
    out
}

#[test]
fn below_the_limit_f_is_untouched_and_above_it_is_scaled_to_it_along_its_direction() {
    let free_bytes = with_limit(None);
    let free = Model::from_blob(free_bytes.as_bytes()).unwrap();
    let mut s = vec![0.0f32; free.scratch_len::<f32>()];
    let speeds: Vec<f64> = points()
        .iter()
        .map(|x| {
            let mut v = [0.0f32; 2];
            common::velocity(&free, x, &mut v, &mut s).unwrap();
            norm(&v.map(f64::from))
        })
        .collect();
    let mut sorted = speeds.clone();
    sorted.sort_by(f64::total_cmp);
    // A limit that half the points exceed.
    let limit = sorted[sorted.len() / 2] as f32;
    let bytes = with_limit(Some(limit));
    let m = Model::from_blob(bytes.as_bytes()).unwrap();
    let (mut below, mut above) = (0, 0);
    for x in points() {
        let (mut v, mut f) = ([0.0f32; 2], [0.0f32; 2]);
        common::velocity(&m, &x, &mut v, &mut s).unwrap();
        common::velocity(&free, &x, &mut f, &mut s).unwrap();
        let (v64, f64_) = (v.map(f64::from), f.map(f64::from));
        if norm(&f64_) <= limit as f64 {
            below += 1;
            assert_eq!(v.map(f32::to_bits), f.map(f32::to_bits), "{x:?}");
        } else {
            above += 1;
            let n = norm(&v64);
            assert!(
                (n - limit as f64).abs() <= 1e-5 * limit as f64,
                "{x:?}: |v| {n} vs {limit}"
            );
            let cos = (v64[0] * f64_[0] + v64[1] * f64_[1]) / (n * norm(&f64_));
            assert!(cos >= 1.0 - 1e-6, "{x:?}: direction changed, cos {cos}");
        }
    }
    assert!(below > 10 && above > 10, "{below} below, {above} above");
}

#[test]
fn the_limited_field_is_exact_in_f32_against_f64_and_its_jacobian_against_differences() {
    let free_bytes = with_limit(None);
    let free = Model::from_blob(free_bytes.as_bytes()).unwrap();
    let limit = 5.0f32;
    let bytes = with_limit(Some(limit));
    let m = Model::from_blob(bytes.as_bytes()).unwrap();
    let mut s32 = vec![0.0f32; m.scratch_len::<f32>()];
    let mut s64 = vec![0.0f64; m.scratch_len::<f64>()];
    let mut sj = vec![JacobianDual::constant(0.0); m.jacobian_scratch_len()];
    let (mut worst, mut checked) = (0.0f64, 0);
    for x in points() {
        let (mut v32, mut v64, mut f) = ([0.0f32; 2], [0.0f64; 2], [0.0f64; 2]);
        common::velocity(&m, &x, &mut v32, &mut s32).unwrap();
        common::velocity(&m, &x.map(f64::from), &mut v64, &mut s64).unwrap();
        common::velocity(&free, &x.map(f64::from), &mut f, &mut s64).unwrap();
        for i in 0..2 {
            worst = worst.max((v32[i] as f64 - v64[i]).abs());
        }
        // The Jacobian where the limit acts, away from its boundary (the
        // limited field is only Lipschitz across it).
        let speed = norm(&f);
        if speed < 1.2 * limit as f64 {
            continue;
        }
        checked += 1;
        common::assert_jacobian_matches_differences(&m, x, &mut s64, &mut sj);
    }
    assert!(checked > 10, "only {checked} points above the limit");
    assert!(worst <= 1e-4 * limit as f64, "f32 vs f64 {worst}");
}

#[test]
fn a_limit_that_is_not_a_positive_finite_speed_is_refused() {
    for bad in [0.0f32, -1.0, f32::NAN, f32::INFINITY] {
        let bytes = with_limit(Some(bad));
        match Model::from_blob(bytes.as_bytes()) {
            Err(BlobError::InvalidField { field }) => assert_eq!(field, "speed_limit", "{bad}"),
            other => panic!("limit {bad}: {other:?}"),
        };
    }
    let small = with_limit(Some(1e-3));
    assert!(Model::from_blob(small.as_bytes()).is_ok());
}

#[test]
fn without_speed_limit_gives_the_field_itself() {
    let bytes = with_limit(Some(1e-3));
    let m = Model::from_blob(bytes.as_bytes()).unwrap();
    let free = m.without_speed_limit();
    assert_eq!(free.header().speed_limit, None);
    let mut s = vec![0.0f32; m.scratch_len::<f32>()];
    let (mut v, mut f) = ([0.0f32; 2], [0.0f32; 2]);
    common::velocity(&m, &[20.0, -3.0], &mut v, &mut s).unwrap();
    common::velocity(&free, &[20.0, -3.0], &mut f, &mut s).unwrap();
    assert!(norm(&v.map(f64::from)) <= 1.0001e-3);
    assert!(norm(&f.map(f64::from)) > 1.0);
}
