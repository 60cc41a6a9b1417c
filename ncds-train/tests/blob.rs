//! The weight blob: round trip, and one distinct error per defect.

mod common;
use common::*;
use ncds_embedded::blob::{encode, AlignedBytes, Blob, ModelKind, CRC32, PREFIX_LEN};
use ncds_embedded::{BlobError, EvalError, Model};

fn fixture() -> (ncds_train::train::Trained, Vec<u8>) {
    let t = random_model(&spec(ModelKind::Metric, 2), 8);
    let b = t.to_blob();
    (t, b)
}

fn parse2(bytes: &[u8]) -> Result<Model<'_>, BlobError> {
    Model::from_blob(bytes)
}

fn payload_offset(b: &[u8]) -> usize {
    u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize
}

#[test]
fn round_trip_preserves_header_and_weights() {
    let (t, b) = fixture();
    let a = AlignedBytes::new(&b);
    let blob = Blob::parse(a.as_bytes()).unwrap();
    let mut want = t.net.header.clone();
    want.payload_len = blob.header.payload_len;
    want.payload_crc = blob.header.payload_crc;
    assert_eq!(blob.header, want);
    let w: Vec<f32> = t.params.iter().map(|&x| x as f32).collect();
    assert_eq!(blob.weights, &w[..]);
    // Read in place: the weights are the blob's own bytes.
    let off = payload_offset(&b);
    assert_eq!(
        blob.weights.as_ptr() as usize,
        a.as_bytes()[off..].as_ptr() as usize
    );
    assert_eq!(off % 16, 0);
    let m = parse2(a.as_bytes()).unwrap();
    let mut v = [0.0f32; 2];
    let mut scratch = vec![0.0f32; m.scratch_len::<f32>()];
    m.velocity(&[30.0f32, 5.0], &mut v, &mut scratch).unwrap();
    assert!(v.iter().all(|v| v.is_finite()));
}

#[test]
fn every_defect_has_its_own_error() {
    let (t, b) = fixture();
    let check = |bytes: Vec<u8>, want: fn(&BlobError) -> bool, what: &str| {
        let a = AlignedBytes::new(&bytes);
        let r = parse2(a.as_bytes()).map(|_| ());
        match r {
            Err(e) => {
                assert!(want(&e), "{what}: got {e:?}");
                assert!(!e.to_string().is_empty());
            }
            Ok(()) => panic!("{what}: accepted"),
        }
    };
    let off = payload_offset(&b);
    // Truncated at every part.
    for cut in [0, 10, PREFIX_LEN + 3, off + 5, b.len() - 1] {
        check(
            b[..cut].to_vec(),
            |e| matches!(e, BlobError::Truncated { .. }),
            "truncated",
        );
    }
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
        let mut w: Vec<f32> = t.params.iter().map(|&x| x as f32).collect();
        w[17] = bad;
        check(
            encode(t.net.header.clone(), &w).unwrap(),
            |e| matches!(e, BlobError::NonFiniteWeight { index: 17 }),
            "nan",
        );
    }
    // A payload that does not match the dims.
    let mut w: Vec<f32> = t.params.iter().map(|&x| x as f32).collect();
    w.push(0.0);
    check(
        encode(t.net.header.clone(), &w).unwrap(),
        |e| matches!(e, BlobError::PayloadLength { .. }),
        "length",
    );
    // Invalid fields.
    let w: Vec<f32> = t.params.iter().map(|&x| x as f32).collect();
    let mut h = t.net.header.clone();
    h.eps = -1.0;
    check(
        encode(h, &w).unwrap(),
        |e| matches!(e, BlobError::InvalidField { field: "eps" }),
        "eps",
    );
    let mut h = t.net.header.clone();
    h.scale = 0.0;
    check(
        encode(h, &w).unwrap(),
        |e| matches!(e, BlobError::InvalidField { field: "scale" }),
        "scale",
    );
    let mut h = t.net.header.clone();
    h.bounds_lo[0] = h.bounds_hi[0];
    check(
        encode(h, &w).unwrap(),
        |e| matches!(e, BlobError::InvalidField { field: "bounds_hi" }),
        "bounds",
    );
    // Past the format's maxima.
    let mut h = t.net.header.clone();
    h.hidden = 513;
    check(
        encode(h, &w).unwrap(),
        |e| {
            matches!(
                e,
                BlobError::TooLarge {
                    field: "hidden",
                    value: 513,
                    max: 512
                }
            )
        },
        "hidden",
    );
    // A build whose scratch is too small refuses the model; slices of the
    // wrong length are refused at evaluation.
    let a = AlignedBytes::new(&b);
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
        m.velocity(&[1.0, 2.0], &mut v, &mut scratch),
        Err(EvalError::Scratch {
            needed: need,
            found: need - 1
        })
    );
    let mut scratch = vec![0.0f32; need];
    assert_eq!(
        m.velocity(&[1.0, 2.0, 3.0], &mut v, &mut scratch),
        Err(EvalError::Dimension {
            expected: 2,
            found: 3
        })
    );
    // One lane, four and eight give the same bits.
    let mut want = [0.0f32; 2];
    let mut full = vec![0.0f32; m.scratch_len::<f32>()];
    m.velocity(&[1.0, 2.0], &mut want, &mut full).unwrap();
    for lanes in [1, 4] {
        let mut s = vec![0.0f32; m.scratch_len_lanes(lanes)];
        m.velocity(&[1.0, 2.0], &mut v, &mut s).unwrap();
        assert_eq!(v.map(f32::to_bits), want.map(f32::to_bits), "lanes {lanes}");
    }
}

#[test]
fn misaligned_memory_is_refused_not_copied() {
    let (_, b) = fixture();
    // Place the blob one byte into an aligned buffer.
    let mut shifted = vec![0u8];
    shifted.extend_from_slice(&b);
    let a = AlignedBytes::new(&shifted);
    let e = parse2(&a.as_bytes()[1..]).unwrap_err();
    assert!(matches!(e, BlobError::Misaligned { offset: 1 }), "{e:?}");
}

#[test]
fn random_corruption_never_panics() {
    let (_, b) = fixture();
    let mut seed = 99u64;
    for _ in 0..3000 {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut x = b.clone();
        let i = (seed >> 33) as usize % x.len();
        x[i] ^= 1 << ((seed >> 20) % 8);
        let cut = if seed.is_multiple_of(5) {
            (seed >> 40) as usize % x.len()
        } else {
            x.len()
        };
        let a = AlignedBytes::new(&x[..cut]);
        let _ = parse2(a.as_bytes());
    }
}
