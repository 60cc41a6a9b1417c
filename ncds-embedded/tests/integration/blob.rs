//! The weight blob, on the committed example (`tests/data/example.ncds`):
//! decoded as `inspect` describes it, re-encoded byte for byte, read in
//! place, and every defect its own error, never a panic.

use crate::common;
use ncds_embedded::blob::{
    encode, AlignedBytes, Blob, Coupling, FieldKind, Header, LatentSpec, ModelKind, PoseSpec,
    CRC32, PREFIX_LEN,
};

use ncds_embedded::{BlobError, EvalError, Model};

const EXAMPLE: &[u8] = include_bytes!("../data/example.ncds");

fn example() -> (Header, Vec<f32>) {
    let a = AlignedBytes::new(EXAMPLE);
    let blob = Blob::parse(a.as_bytes()).expect("the example blob parses");
    (blob.header, blob.weights.to_vec())
}

fn payload_offset(b: &[u8]) -> usize {
    u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize
}

/// Parses `bytes` from aligned memory as the firmware does at boot.
fn boot(bytes: &[u8]) -> Result<(), BlobError> {
    let a = AlignedBytes::new(bytes);
    Model::from_blob(a.as_bytes()).map(|_| ())
}

#[test]
fn the_example_decodes_to_what_inspect_prints() {
    let (h, w) = example();
    assert_eq!(h.kind, ModelKind::Metric);
    assert_eq!((h.dim, h.hidden, h.quadrature), (2, 8, 4));
    assert_eq!(h.field, FieldKind::Network);
    let flow = h.flow.expect("the metric kind has a flow");
    assert_eq!((flow.layers, flow.hidden), (2, 8));
    assert_eq!(h.section_lens(), (132, 0, 212));
    assert_eq!(w.len(), 344);
    assert_eq!(h.payload_len, 1376);
    assert_eq!(h.payload_crc, 0xe45a_a897);
    assert_eq!(h.shift.as_slice(), [5.0, 5.0]);
    assert_eq!(h.meta.source.as_str(), "csv:spirals.csv");
    let inspect = include_str!("../data/example.inspect.txt");
    assert!(inspect.contains("weights         344 f32 (field 132, extras 0, flow 212), 1376 bytes"));
    assert!(inspect.contains("payload crc32   0xe45aa897"));
    let a = AlignedBytes::new(EXAMPLE);
    let m = Model::from_blob(a.as_bytes()).unwrap();
    let scratch = format!(
        "scratch         {} f32 with 8 lanes, {} with 1 ",
        m.scratch_len_lanes(8),
        m.scratch_len_lanes(1)
    );
    assert!(inspect.contains(&scratch), "{scratch}");
}

#[test]
fn re_encoding_the_example_gives_its_bytes_and_the_weights_are_read_in_place() {
    let (h, w) = example();
    assert_eq!(encode(h, &w).unwrap(), EXAMPLE);
    let a = AlignedBytes::new(EXAMPLE);
    let blob = Blob::parse(a.as_bytes()).unwrap();
    let off = payload_offset(EXAMPLE);
    assert_eq!(off % 16, 0);
    assert_eq!(
        blob.weights.as_ptr() as usize,
        a.as_bytes()[off..].as_ptr() as usize
    );
    let m = Model::from_blob(a.as_bytes()).unwrap();
    let mut v = [0.0f32; 2];
    let mut scratch = vec![0.0f32; m.scratch_len::<f32>()];
    common::velocity(&m, &[30.0f32, 5.0], &mut v, &mut scratch).unwrap();
    assert!(v.iter().all(|v| v.is_finite()));
    common::velocity(&m, &[5.0f32, 5.0], &mut v, &mut scratch).unwrap();
    assert!(v.iter().all(|c| c.abs() < 1e-5), "f(target) = {v:?}");
}

#[test]
fn every_defect_has_its_own_error() {
    let (h, w) = example();
    let b = EXAMPLE.to_vec();
    let check = |bytes: Vec<u8>, want: fn(&BlobError) -> bool, what: &str| match boot(&bytes) {
        Err(e) => {
            assert!(want(&e), "{what}: got {e:?}");
            assert!(!e.to_string().is_empty());
        }
        Ok(()) => panic!("{what}: accepted"),
    };
    let off = payload_offset(&b);
    let mut x = b.clone();
    x[0] = b'X';
    check(x, |e| matches!(e, BlobError::BadMagic(_)), "magic");
    let mut x = b.clone();
    x[4] = 9;
    check(
        x,
        |e| matches!(e, BlobError::UnsupportedVersion(9)),
        "version",
    );
    let mut x = b.clone();
    x[PREFIX_LEN + 2] ^= 0x40;
    check(
        x,
        |e| matches!(e, BlobError::HeaderCrc { .. }),
        "header crc",
    );
    let mut x = b.clone();
    x[off + 7] ^= 0x01;
    check(
        x,
        |e| matches!(e, BlobError::PayloadCrc { .. }),
        "payload crc",
    );
    // Garbage header with a valid CRC.
    let mut x = b.clone();
    let hl = u16::from_le_bytes([b[6], b[7]]) as usize;
    for byte in &mut x[PREFIX_LEN..PREFIX_LEN + hl] {
        *byte = 0xff;
    }
    let crc = CRC32.checksum(&x[PREFIX_LEN..PREFIX_LEN + hl]);
    x[8..12].copy_from_slice(&crc.to_le_bytes());
    check(x, |e| matches!(e, BlobError::HeaderDecode), "header decode");
    // Payload offset not a multiple of 16.
    let mut x = b.clone();
    x[12..16].copy_from_slice(&((off + 4) as u32).to_le_bytes());
    check(x, |e| matches!(e, BlobError::Misaligned { .. }), "offset");
    // NaN and inf weights (valid CRC).
    for bad in [f32::NAN, f32::INFINITY] {
        let mut w = w.clone();
        w[17] = bad;
        check(
            encode(h.clone(), &w).unwrap(),
            |e| matches!(e, BlobError::NonFiniteWeight { index: 17 }),
            "nan",
        );
    }
    // A payload that does not match the dims.
    let mut longer = w.clone();
    longer.push(0.0);
    check(
        encode(h.clone(), &longer).unwrap(),
        |e| matches!(e, BlobError::PayloadLength { .. }),
        "length",
    );
    // Invalid fields.
    let with = |f: fn(&mut Header)| {
        let mut h = h.clone();
        f(&mut h);
        encode(h, &w).unwrap()
    };
    let field = |name: &'static str| move |e: &BlobError| matches!(e, BlobError::InvalidField { field } if *field == name);
    assert!(field("eps")(&boot(&with(|h| h.eps = -1.0)).unwrap_err()));
    // ε = 0 leaves −JᵀJ only semidefinite: no guarantee holds, so refused,
    // but for an unconstrained field, which does not read it.
    assert!(field("eps")(&boot(&with(|h| h.eps = 0.0)).unwrap_err()));
    assert!(boot(&with(|h| {
        h.eps = 0.0;
        h.unconstrained = true;
    }))
    .is_ok());
    assert!(field("scale")(&boot(&with(|h| h.scale = 0.0)).unwrap_err()));
    let equal_bounds = with(|h| h.bounds_lo[0] = h.bounds_hi[0]);
    assert!(field("bounds_hi")(&boot(&equal_bounds).unwrap_err()));
    // The latent option: 1 ≤ d < D, a finite positive decay, metric only.
    fn latent(dim: u16, decay: f32) -> Option<LatentSpec> {
        Some(LatentSpec { dim, decay })
    }
    assert!(field("latent.dim")(
        &boot(&with(|h| h.latent = latent(0, 2.0))).unwrap_err()
    ));
    assert!(field("latent.dim")(
        &boot(&with(|h| h.latent = latent(2, 2.0))).unwrap_err()
    ));
    for bad in [
        |h: &mut Header| h.latent = latent(1, 0.0),
        |h: &mut Header| h.latent = latent(1, f32::NAN),
        |h: &mut Header| h.latent = latent(1, -1.0),
    ] {
        assert!(field("latent.decay")(&boot(&with(bad)).unwrap_err()));
    }
    let anchored = with(|h| {
        h.kind = ModelKind::Anchored;
        h.flow = None;
        h.latent = latent(1, 2.0);
    });
    assert!(field("latent")(&boot(&anchored).unwrap_err()));
    // A valid latent header sizes the field for d inputs: the example's
    // D-input field weights no longer match.
    let one = with(|h| h.latent = latent(1, 2.0));
    assert!(
        matches!(boot(&one), Err(BlobError::PayloadLength { expected, found }) if expected < found)
    );
    // The pose option: D = 6 (the example is 2-D), a unit target, a ball
    // radius in (0, π), a positive rotation scale.
    fn pose(target: [f32; 4], radius: f32, rot_scale: f32) -> Option<PoseSpec> {
        Some(PoseSpec {
            target,
            radius,
            rot_scale,
        })
    }
    let unit = [0.6, 0.0, 0.8, 0.0];
    assert!(field("pose")(
        &boot(&with(|h| h.pose = pose([0.6, 0.0, 0.8, 0.0], 3.0, 40.0))).unwrap_err()
    ));
    let mut six = h.clone();
    six.dim = 6;
    for v in [&mut six.shift, &mut six.bounds_lo, &mut six.bounds_hi] {
        let last = *v.last().unwrap();
        while v.len() < 6 {
            v.push(last).unwrap();
        }
    }
    let six_with = |p: Option<PoseSpec>| {
        let mut h = six.clone();
        h.pose = p;
        encode(h, &w).unwrap()
    };
    for (p, name) in [
        (pose([0.6, 0.0, 0.79, 0.0], 3.0, 40.0), "pose.target"),
        (pose([0.0; 4], 3.0, 40.0), "pose.target"),
        (pose([f32::NAN, 0.0, 0.0, 1.0], 3.0, 40.0), "pose.target"),
        (pose(unit, core::f32::consts::PI, 40.0), "pose.radius"),
        (pose(unit, 0.0, 40.0), "pose.radius"),
        (pose(unit, 3.0, 0.0), "pose.rot_scale"),
        (pose(unit, 3.0, f32::INFINITY), "pose.rot_scale"),
    ] {
        assert!(
            field(name)(&boot(&six_with(p)).unwrap_err()),
            "{name}: {p:?}"
        );
    }
    // A valid pose header of the 2-D example's weights: only the payload
    // length is wrong (the dims say 6).
    assert!(matches!(
        boot(&six_with(pose(unit, 3.0, 40.0))),
        Err(BlobError::PayloadLength { .. })
    ));
    // Spline couplings: 2 … 32 bins, a finite positive bound, and a payload
    // sized for 3K − 1 outputs per transformed coordinate.
    fn spline(bins: u8, bound: f32) -> impl Fn(&mut Header) {
        move |h: &mut Header| {
            if let Some(f) = h.flow.as_mut() {
                f.coupling = Coupling::Spline { bins, bound };
            }
        }
    }
    let with_spline = |bins: u8, bound: f32| {
        let mut h = h.clone();
        spline(bins, bound)(&mut h);
        encode(h, &w).unwrap()
    };
    for bins in [0, 1, 33] {
        assert!(field("flow.coupling.bins")(
            &boot(&with_spline(bins, 2.0)).unwrap_err()
        ));
    }
    for bound in [0.0, -1.0, f32::INFINITY, f32::NAN] {
        assert!(field("flow.coupling.bound")(
            &boot(&with_spline(8, bound)).unwrap_err()
        ));
    }
    assert!(
        matches!(boot(&with_spline(8, 2.0)), Err(BlobError::PayloadLength { expected, found }) if expected > found)
    );
    // 32 bins at D = 64: 95 · 32 conditioner outputs, past the maximum.
    let mut wide = h.clone();
    wide.dim = 64;
    for v in [&mut wide.shift, &mut wide.bounds_lo, &mut wide.bounds_hi] {
        let fill = v[0];
        v.clear();
        v.extend(std::iter::repeat_n(fill, 64));
    }
    wide.bounds_hi.iter_mut().for_each(|b| *b = 1e3);
    wide.bounds_lo.iter_mut().for_each(|b| *b = -1e3);
    wide.shift.iter_mut().for_each(|b| *b = 0.0);
    spline(32, 2.0)(&mut wide);
    assert!(matches!(
        wide.validate(),
        Err(BlobError::TooLarge {
            field: "flow.coupling.bins",
            value: 3040,
            max: 1024
        })
    ));
    // Past the format's maxima.
    assert!(matches!(
        boot(&with(|h| h.hidden = 513)),
        Err(BlobError::TooLarge {
            field: "hidden",
            value: 513,
            max: 512
        })
    ));
}

#[test]
fn scratch_and_state_lengths_are_checked_and_every_lane_count_gives_the_same_bits() {
    let a = AlignedBytes::new(EXAMPLE);
    let m = Model::from_blob(a.as_bytes()).unwrap();
    let need = m.scratch_len_lanes(1);
    assert!(matches!(
        m.check_capacity(need - 1),
        Err(BlobError::TooLarge {
            field: "scratch",
            ..
        })
    ));
    assert!(m.check_capacity(need).is_ok());
    let mut v = [0.0f32; 2];
    let mut scratch = vec![0.0f32; need - 1];
    assert_eq!(
        common::velocity(&m, &[1.0, 2.0], &mut v, &mut scratch),
        Err(EvalError::Scratch {
            needed: need,
            found: need - 1
        })
    );
    let mut scratch = vec![0.0f32; need];
    assert_eq!(
        common::velocity(&m, &[1.0, 2.0, 3.0], &mut v, &mut scratch),
        Err(EvalError::Dimension {
            expected: 2,
            found: 3
        })
    );
    let mut want = [0.0f32; 2];
    let mut full = vec![0.0f32; m.scratch_len::<f32>()];
    common::velocity(&m, &[1.0, 2.0], &mut want, &mut full).unwrap();
    for lanes in [1, 4] {
        let mut s = vec![0.0f32; m.scratch_len_lanes(lanes)];
        common::velocity(&m, &[1.0, 2.0], &mut v, &mut s).unwrap();
        assert_eq!(v.map(f32::to_bits), want.map(f32::to_bits), "lanes {lanes}");
    }
}

#[test]
fn misaligned_memory_is_refused_not_copied() {
    let mut shifted = vec![0u8];
    shifted.extend_from_slice(EXAMPLE);
    let a = AlignedBytes::new(&shifted);
    let e = Model::from_blob(&a.as_bytes()[1..]).unwrap_err();
    assert!(matches!(e, BlobError::Misaligned { offset: 1 }), "{e:?}");
}

#[test]
fn every_truncation_is_an_error_naming_the_part_cut() {
    for cut in 0..EXAMPLE.len() {
        match boot(&EXAMPLE[..cut]) {
            Err(BlobError::Truncated {
                part,
                needed,
                found,
            }) => {
                assert_eq!(found, cut, "cut {cut}");
                assert!(needed > cut, "cut {cut}: needs {needed}");
                assert!(["prefix", "header", "payload"].contains(&part));
            }
            other => panic!("cut at {cut} of {}: {other:?}", EXAMPLE.len()),
        }
    }
}

#[test]
fn every_flipped_bit_of_prefix_and_header_is_an_error() {
    let hl = u16::from_le_bytes([EXAMPLE[6], EXAMPLE[7]]) as usize;
    for i in 0..PREFIX_LEN + hl {
        for bit in 0..8 {
            let mut x = EXAMPLE.to_vec();
            x[i] ^= 1 << bit;
            // The header CRC covers the header; the prefix's fields are
            // each checked (magic, version, length, CRC, offset).
            assert!(boot(&x).is_err(), "byte {i} bit {bit} accepted");
        }
    }
}

#[test]
fn every_header_byte_set_to_any_value_is_an_error_or_a_valid_model_never_a_panic() {
    // With the CRC recomputed, the header decoder and the field checks see
    // every value of every header byte.
    let hl = u16::from_le_bytes([EXAMPLE[6], EXAMPLE[7]]) as usize;
    let mut accepted = 0;
    for i in PREFIX_LEN..PREFIX_LEN + hl {
        for value in 0..=255u8 {
            let mut x = EXAMPLE.to_vec();
            x[i] = value;
            let crc = CRC32.checksum(&x[PREFIX_LEN..PREFIX_LEN + hl]);
            x[8..12].copy_from_slice(&crc.to_le_bytes());
            let a = AlignedBytes::new(&x);
            if let Ok(m) = Model::from_blob(a.as_bytes()) {
                // A header that still describes a valid model must evaluate.
                let mut v = vec![0.0f32; m.dim()];
                let mut s = vec![0.0f32; m.scratch_len::<f32>()];
                let x0 = vec![1.0f32; m.dim()];
                common::velocity(&m, &x0, &mut v, &mut s).unwrap();
                accepted += 1;
            };
        }
    }
    // The unchanged byte values and the free ones (eps, scale, bounds,
    // metadata) are accepted; the rest are refused.
    assert!(accepted >= hl, "{accepted} of {}", 256 * hl);
}

/// A SEDS blob of `k` components at dimension 2 on the example's
/// normalization, random weights.
fn seds_blob(k: u16, tweak: fn(&mut Header)) -> Vec<u8> {
    let (mut h, _) = example();
    h.kind = ModelKind::Seds;
    h.hidden = k;
    h.field = FieldKind::Linear;
    h.flow = None;
    h.skew = true;
    h.eps = 0.05;
    h.quadrature = 1;
    tweak(&mut h);
    let n = ncds_embedded::gmr::gmr_param_count(2, k as usize, &h.form());
    let mut s = 7u32;
    let w: Vec<f32> = (0..n)
        .map(|_| {
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (s >> 8) as f32 / (1 << 23) as f32 - 1.0
        })
        .collect();
    encode(h, &w).unwrap()
}

#[test]
fn a_seds_blob_loads_and_its_fields_are_checked() {
    assert!(boot(&seds_blob(5, |_| {})).is_ok());
    let field = |name: &'static str, b: Vec<u8>| {
        assert!(
            matches!(boot(&b), Err(BlobError::InvalidField { field }) if field == name),
            "{name}: {:?}",
            boot(&b)
        )
    };
    field("hidden", seds_blob(0, |_| {}));
    field("eps", seds_blob(3, |h| h.eps = 0.0));
    field("unconstrained", seds_blob(3, |h| h.unconstrained = true));
    field(
        "flow",
        seds_blob(3, |h| {
            h.flow = Some(ncds_embedded::blob::FlowSpec {
                layers: 1,
                hidden: 4,
                max_log_scale: 1.0,
                coupling: ncds_embedded::blob::Coupling::Affine,
            })
        }),
    );
    assert!(matches!(
        boot(&seds_blob(65, |_| {})),
        Err(BlobError::TooLarge {
            field: "hidden",
            value: 65,
            max: 64
        })
    ));
}

#[test]
fn a_seds_model_is_exact_in_f32_against_f64_and_its_jacobian_against_differences() {
    let bytes = AlignedBytes::new(&seds_blob(4, |_| {}));
    let m = Model::from_blob(bytes.as_bytes()).unwrap();
    let target = m.target().to_vec();
    let mut s32 = vec![0.0f32; m.scratch_len::<f32>()];
    let mut s64 = vec![0.0f64; m.scratch_len::<f64>()];
    let mut sj = vec![ncds_embedded::JacobianDual::constant(0.0); m.jacobian_scratch_len()];
    let mut largest = 0.0f64;
    let mut worst = 0.0f64;
    for (a, b) in [(3.0f32, -4.0f32), (-20.0, 10.0), (0.5, 0.25), (15.0, 30.0)] {
        let x = [target[0] + a, target[1] + b];
        let (mut v32, mut v64) = ([0.0f32; 2], [0.0f64; 2]);
        common::velocity(&m, &x, &mut v32, &mut s32).unwrap();
        common::velocity(&m, &x.map(|v| v as f64), &mut v64, &mut s64).unwrap();
        for i in 0..2 {
            largest = largest.max(v64[i].abs());
            worst = worst.max((v32[i] as f64 - v64[i]).abs());
        }
        common::assert_jacobian_matches_differences(&m, x, &mut s64, &mut sj);
    }
    assert!(worst <= 1e-4 * largest, "f32 vs f64 {worst} of {largest}");
}
