//! Stacked LASA sets (LASA-4D/8D): shapes concatenated along the coordinate
//! axis load as one D = 2·n set, train, and converge. Needs the LASA data
//! (installed by scripts/setup.sh); fails, never skips, without it.

use ncds_embedded::blob::ModelKind;
use ncds_train::{data, deployed, eval, spec::ModelSpec, train};

#[test]
fn stacked_shapes_concatenate_coordinates() {
    let dir = data::lasa_dir(None).expect("LASA data must be installed for this test");
    let angle = data::load_lasa(&dir, "Angle").unwrap();
    let sine = data::load_lasa(&dir, "Sine").unwrap();
    let both = data::load_lasa(&dir, "Angle,Sine").unwrap();
    assert_eq!(both.dim(), 4);
    assert_eq!(both.demos.len(), angle.demos.len());
    for ((b, a), s) in both.demos.iter().zip(&angle.demos).zip(&sine.demos) {
        assert_eq!(b.x.len(), a.x.len());
        for ((bx, ax), sx) in b.x.iter().zip(&a.x).zip(&s.x) {
            assert_eq!(&bx[..2], &ax[..]);
            assert_eq!(&bx[2..], &sx[..]);
        }
    }
    let eight = data::load_lasa(&dir, "Angle,Line,Sine,JShape").unwrap();
    assert_eq!(eight.dim(), 8);
    assert!(data::load_lasa(&dir, "Angle,NoSuchShape").is_err());
}

#[test]
fn a_4d_stacked_model_trains_and_converges() {
    let dir = data::lasa_dir(None).expect("LASA data must be installed for this test");
    let raw = data::load_lasa(&dir, "Angle,Sine").unwrap();
    let ds = data::preprocess(&raw, train::DEFAULT_DOWNSAMPLE);
    let mut spec = ModelSpec::defaults(ModelKind::Metric, 4);
    spec.hidden = 48;
    let cfg = train::TrainConfig {
        progress: false,
        ..Default::default()
    };
    let t = train::train(&spec, &ds, &cfg);
    let m = deployed::load_bytes(&t.to_blob(), "LASA-4D").unwrap();
    let r = eval::evaluate(&m, &data::preprocess(&raw, 1));
    eprintln!(
        "LASA-4D (Angle,Sine): trained {:.1} s, DTWD/pt {:.3} mm, after 3T {:.4} mm, max dV/dt/V {:?}",
        t.seconds, r.dtwd_point_mean, r.dist_after_3t_max, r.v_rate_max
    );
    assert!(
        r.dist_after_3t_max <= 0.5,
        "{} mm from the target after 3T",
        r.dist_after_3t_max
    );
    assert!(
        r.dist_after_3t_max_1ms <= 0.5,
        "{} mm from the target after 3T at 1 ms steps",
        r.dist_after_3t_max_1ms
    );
    assert_eq!(r.f_at_target, 0.0);
    assert!(r.v_rate_max.unwrap() <= 0.99 * -2.0 * t.net.header.eps as f64);
    // A fit, not a fixed point: far better than standing still at the starts.
    assert!(r.dtwd_point_mean < 15.0, "DTWD/pt {}", r.dtwd_point_mean);
}
