//! Pose models (`demo,t,x,y,z,qw,qx,qy,qz`): training, the twist in f32
//! against f64 on the same weights, SO(3) rollouts, the CLI's columns and
//! errors.

use crate::common;
use common::*;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use ncds_embedded::blob::{ModelKind, PoseSpec};
use ncds_embedded::so3;
use ncds_train::deployed::load_bytes;
use ncds_train::pose_data::{pose_of, rollout_pose, TWIST_COLUMNS};
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ncds-pose-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// `ncds-train train --csv CSV`, which must fail: its stderr.
fn train_err(csv: &std::path::Path) -> String {
    run_err(&mut train_csv(csv, &tmp("bad.ncds")))
}

/// The target orientation of [`pose_csv`].
fn target() -> UnitQuaternion<f64> {
    so3::exp(&Vector3::new(0.4, -0.3, 0.6))
}

/// Three demos: a spiral in the plane lifted to R³ ending at (5, 5, 2),
/// orientations `q* ⊗ Exp(r(t))` with `r` turning and shrinking from up
/// to 100° to 0; demo 1 stores its quaternions with the other sign.
fn pose_csv() -> String {
    let mut s = String::from("demo,t,x,y,z,qw,qx,qy,qz\n");
    for d in 0..3 {
        for i in 0..=60 {
            let t = i as f64 * 0.05;
            let fade = 1.0 - t / 3.0;
            let a = 1.2 * t + d as f64;
            let (x, y) = (5.0 + 40.0 * fade * a.cos(), 5.0 + 40.0 * fade * a.sin());
            let z = 2.0 + 10.0 * fade * (x / 40.0).tanh();
            let r = Vector3::new(a.cos(), a.sin(), 0.5 + 0.2 * d as f64) * (1.5 * fade);
            let mut q = (target() * so3::exp(&r)).into_inner();
            if d == 1 {
                q = -q;
            }
            s += &format!("d{d},{t},{x},{y},{z},{},{},{},{}\n", q.w, q.i, q.j, q.k);
        }
    }
    s
}

#[test]
fn pose_models_train_deterministically_and_answer_twists_and_pose_rollouts() {
    let csv = tmp("pose.csv");
    std::fs::write(&csv, pose_csv()).unwrap();
    let (a, b) = (tmp("a.ncds"), tmp("b.ncds"));
    for out in [&a, &b] {
        run_ok(train_csv(&csv, out).args(["--epochs", "40", "--fit-retries", "0", "--quiet"]));
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    // The M4F preset sizes a pose model with 5 couplings.
    let preset = tmp("preset.ncds");
    run_ok(train_csv(&csv, &preset).args(["--preset", "m4f-1khz", "--epochs", "1", "--quiet"]));
    let info = run_ok(bin().arg("inspect").arg(&preset));
    assert!(
        info.contains("flow            5 affine couplings, hidden 16,"),
        "{info}"
    );
    assert!(
        info.contains("quadrature      Gauss-Legendre, 4 nodes"),
        "{info}"
    );
    // The latent option on a pose model: the field on 3 of the 6 flow
    // coordinates; eval checks its rate, every start reaches the target.
    let latent = tmp("latent.ncds");
    run_ok(train_csv(&csv, &latent).args([
        "--latent",
        "3",
        "--epochs",
        "40",
        "--fit-retries",
        "0",
        "--quiet",
    ]));
    let info = run_ok(bin().arg("inspect").arg(&latent));
    assert!(
        info.contains("latent          d = 3 of D = 6") && info.contains("pose  "),
        "{info}"
    );
    let (_, le) = eval_csv(&latent, &csv, &tmp("latent-eval.json"));
    assert!(le["v_rate_max"].as_f64().unwrap() <= 0.99 * le["v_rate_bound"].as_f64().unwrap());
    assert!(
        le["pose"]["final_angle_deg_max"].as_f64().unwrap() < 0.5,
        "{le}"
    );
    let report = run_ok(bin().arg("inspect").arg(&a));
    assert!(report.contains("dim             6"), "{report}");
    assert!(
        report.contains("pose            state (x, y, z, lambda u)"),
        "{report}"
    );
    // The target pose is the demos' common end.
    let t = target();
    let line = report
        .lines()
        .find(|l| l.starts_with("target pose"))
        .expect("a target pose line");
    assert!(line.contains("[5.0000, 5.0000, 2.0000]"), "{line}");
    assert!(line.contains(&format!("{:.6}", t.w)), "{line} {t}");

    // query answers twists; rollout writes poses.
    let starts = tmp("starts.csv");
    let q0 = t * so3::exp(&Vector3::new(0.0, 2.0, 0.5));
    std::fs::write(
        &starts,
        format!(
            "x,y,z,qw,qx,qy,qz\n45,5,12,{},{},{},{}\n5,5,2,{},{},{},{}\n",
            q0.w, q0.i, q0.j, q0.k, t.w, t.i, t.j, t.k
        ),
    )
    .unwrap();
    let q = tmp("q.csv");
    run_ok(bin().arg("query").arg(&a).arg(&starts).arg("-o").arg(&q));
    let text = std::fs::read_to_string(&q).unwrap();
    assert_eq!(text.lines().next().unwrap(), TWIST_COLUMNS.join(","));
    let at_target: Vec<f64> = text
        .lines()
        .nth(2)
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(
        at_target.iter().all(|v| v.abs() < 1e-3),
        "twist at the target {at_target:?}"
    );
    let r = tmp("r.csv");
    let text = rollout_csv(&a, &starts, &["--steps", "600"], &r);
    assert_eq!(text.lines().next().unwrap(), "start,t,x,y,z,qw,qx,qy,qz");
    // Both rollouts end on the target pose (12 s, 4 demo durations).
    for start in ["0", "1"] {
        let last: Vec<f64> = text
            .lines()
            .rfind(|l| l.starts_with(&format!("{start},")))
            .unwrap()
            .split(',')
            .skip(2)
            .map(|v| v.parse().unwrap())
            .collect();
        let dp =
            ((last[0] - 5.0).powi(2) + (last[1] - 5.0).powi(2) + (last[2] - 2.0).powi(2)).sqrt();
        let qe = UnitQuaternion::new_normalize(Quaternion::new(last[3], last[4], last[5], last[6]));
        let angle = so3::geodesic(&qe, &t).to_degrees();
        assert!(
            dp < 0.05 && angle < 0.05,
            "start {start}: {dp} mm, {angle} deg"
        );
        assert!((qe.norm() - 1.0).abs() < 1e-9);
    }

    // eval reports the pose metrics.
    let json = tmp("eval.json");
    let (_, e) = eval_csv(&a, &csv, &json);
    let p = &e["pose"];
    for key in [
        "position_dtwd_point_mean",
        "rotation_error_deg_mean",
        "rotation_error_deg_max",
        "final_position_max",
        "final_angle_deg_max",
    ] {
        assert!(p[key].as_f64().unwrap().is_finite(), "{key}: {p}");
    }
    assert!(p["final_angle_deg_max"].as_f64().unwrap() < 0.5, "{p}");
    // plot draws the positions in 3-D with the tool's frames: red, green
    // and blue strokes on white.
    let png = tmp("pose.png");
    run_ok(
        bin()
            .arg("plot")
            .arg(&a)
            .arg("--csv")
            .arg(&csv)
            .arg("-o")
            .arg(&png),
    );
    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (900, 900));
    let count = |f: fn(&image::Rgb<u8>) -> bool| img.pixels().filter(|p| f(p)).count();
    assert!(count(|p| p[0] > 180 && p[1] < 80 && p[2] < 80) > 200, "red");
    assert!(
        count(|p| p[1] > 130 && p[0] < 80 && p[2] < 80) > 50,
        "green frames"
    );
    assert!(
        count(|p| p[2] > 180 && p[0] < 80 && p[1] < 100) > 50,
        "blue frames"
    );
    let err = run_err(
        bin()
            .arg("plot")
            .arg(&a)
            .arg("--csv")
            .arg(&csv)
            .arg("--trajectories")
            .arg(&r)
            .arg("-o")
            .arg(&png),
    );
    assert!(err.contains("pose rollouts"), "{err}");
    assert!(e["v_rate_max"].as_f64().unwrap() <= 0.99 * e["v_rate_bound"].as_f64().unwrap());
}

#[test]
fn bad_quaternions_and_mismatched_inputs_are_errors_naming_the_line() {
    let csv = tmp("bad.csv");
    let good = pose_csv();
    let mut lines: Vec<String> = good.lines().map(str::to_string).collect();
    let case = |lines: &[String], line: usize, q: &str| {
        let mut l = lines.to_vec();
        let f: Vec<&str> = l[line - 1].split(',').collect();
        l[line - 1] = format!("{},{},{},{},{},{q}", f[0], f[1], f[2], f[3], f[4]);
        l.join("\n") + "\n"
    };
    for (q, what) in [
        ("0,0,0,0", "norm 0"),
        ("NaN,0,0,1", "not finite"),
        ("2,0,0,0", "norm 2"),
    ] {
        std::fs::write(&csv, case(&lines, 7, q)).unwrap();
        let e = train_err(&csv);
        assert!(e.contains("line 7"), "{what}: {e}");
        assert!(
            e.contains("qw,qx,qy,qz") || e.contains("not finite"),
            "{what}: {e}"
        );
    }
    // Pose columns out of order.
    lines[0] = "demo,t,x,y,z,qx,qw,qy,qz".into();
    std::fs::write(&csv, lines.join("\n") + "\n").unwrap();
    let e = train_err(&csv);
    assert!(e.contains("line 1, column 6") && e.contains("`qw`"), "{e}");
    // A pose model refuses state starts and state options.
    let good_csv = tmp("good.csv");
    std::fs::write(&good_csv, good).unwrap();
    let m = tmp("m.ncds");
    run_ok(train_csv(&good_csv, &m).args(["--epochs", "2", "--fit-retries", "0", "--quiet"]));
    let states = tmp("states.csv");
    std::fs::write(&states, "x1,x2,x3,x4,x5,x6\n0,0,0,0,0,0\n").unwrap();
    let e = run_err(
        bin()
            .arg("query")
            .arg(&m)
            .arg(&states)
            .arg("-o")
            .arg(tmp("o.csv")),
    );
    assert!(e.contains("x,y,z,qw,qx,qy,qz"), "{e}");
    let e = run_err(
        bin()
            .arg("query")
            .arg(&m)
            .arg(&good_csv)
            .arg("--jacobian")
            .arg("-o")
            .arg(tmp("o.csv")),
    );
    assert!(e.contains("twists"), "{e}");
}

/// [`pose_csv`] with its positions in units of `1/k` (`k` = 1e-3: metres
/// of a set in mm).
fn pose_csv_in_units(k: f64) -> String {
    let mut lines = pose_csv().lines().map(String::from).collect::<Vec<_>>();
    for l in lines.iter_mut().skip(1) {
        let mut f: Vec<String> = l.split(',').map(String::from).collect();
        for v in &mut f[2..5] {
            *v = format!("{:e}", k * v.parse::<f64>().unwrap());
        }
        *l = f.join(",");
    }
    lines.join("\n") + "\n"
}

#[test]
fn the_unit_of_the_positions_scales_the_states_and_nothing_else() {
    use ncds_train::data::parse_demos_csv;
    let one = parse_demos_csv(pose_csv_in_units(1.0).as_bytes(), "mm.csv").unwrap();
    for k in [1e-3, 1e-12, 1e12] {
        let ds = parse_demos_csv(pose_csv_in_units(k).as_bytes(), "k.csv").unwrap();
        let (s1, sk) = (one.pose.unwrap(), ds.pose.unwrap());
        assert_eq!(sk.target, s1.target, "k = {k}");
        let ratio = sk.rot_scale as f64 / (k * s1.rot_scale as f64);
        assert!(
            (ratio - 1.0).abs() < 1e-6,
            "k = {k}: rot_scale {}",
            sk.rot_scale
        );
        for (a, b) in one.demos.iter().zip(&ds.demos) {
            for (xa, xb) in a.x.iter().zip(&b.x) {
                for (va, vb) in xa.iter().zip(xb) {
                    assert!(
                        (vb - k * va).abs() <= 1e-5 * k * (1.0 + va.abs()),
                        "k = {k}: {xa:?} {xb:?}"
                    );
                }
            }
        }
    }
}

/// [`pose_csv`]'s motion sampled at 1 kHz for 3 s, with Gaussian noise of
/// `mm` per position coordinate and of `deg` per component of a body-frame
/// rotation vector on every sample but each demo's last.
fn dense_pose_csv(mm: f64, deg: f64) -> String {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut gauss = move || {
        let (u, v): (f64, f64) = (rng.gen_range(1e-12..1.0), rng.gen());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let mut s = String::from("demo,t,x,y,z,qw,qx,qy,qz\n");
    for d in 0..2 {
        for i in 0..=3000 {
            let t = i as f64 * 1e-3;
            let fade = 1.0 - t / 3.0;
            let a = 1.2 * t + d as f64;
            let mut p = Vector3::new(40.0 * fade * a.cos(), 40.0 * fade * a.sin(), 10.0 * fade);
            let r = Vector3::new(a.cos(), a.sin(), 0.5) * (1.5 * fade);
            let mut q = target() * so3::exp(&r);
            if i < 3000 {
                p += Vector3::new(gauss(), gauss(), gauss()) * mm;
                let delta = Vector3::new(gauss(), gauss(), gauss()) * deg.to_radians();
                q *= so3::exp(&delta);
            }
            // Demo 1 stores every quaternion with the other sign.
            let q = if d == 1 {
                -q.into_inner()
            } else {
                q.into_inner()
            };
            s += &format!(
                "d{d},{t},{},{},{},{},{},{},{}\n",
                p.x, p.y, p.z, q.w, q.i, q.j, q.k
            );
        }
    }
    s
}

/// Mean position error (mm) and geodesic angle (degrees) between the poses
/// of two pose sets of the same samples, each through its own spec.
fn pose_errors(a: &ncds_train::data::Dataset, b: &ncds_train::data::Dataset) -> (f64, f64) {
    let (sa, sb) = (a.pose.unwrap(), b.pose.unwrap());
    let (mut mm, mut deg, mut n) = (0.0, 0.0, 0.0);
    for (da, db) in a.demos.iter().zip(&b.demos) {
        for (xa, xb) in da.x.iter().zip(&db.x) {
            let (pa, pb) = (pose_of(&sa, xa), pose_of(&sb, xb));
            mm += (0..3).map(|k| (pa[k] - pb[k]).powi(2)).sum::<f64>().sqrt();
            let (qa, qb) = (
                UnitQuaternion::from_quaternion(Quaternion::new(pa[3], pa[4], pa[5], pa[6])),
                UnitQuaternion::from_quaternion(Quaternion::new(pb[3], pb[4], pb[5], pb[6])),
            );
            deg += qa.angle_to(&qb).to_degrees();
            n += 1.0;
        }
    }
    (mm / n, deg / n)
}

#[test]
fn pose_demos_are_smoothed_in_their_states_to_rotations_near_the_noise_free_ones() {
    use ncds_train::data::parse_demos_csv;
    let clean = parse_demos_csv(dense_pose_csv(0.0, 0.0).as_bytes(), "clean.csv").unwrap();
    let noisy = parse_demos_csv(dense_pose_csv(0.3, 2.0).as_bytes(), "noisy.csv").unwrap();
    let smoothed = ncds_train::smooth::smooth(&noisy, 0.01);
    let (mm_noisy, deg_noisy) = pose_errors(&noisy, &clean);
    let (mm_smooth, deg_smooth) = pose_errors(&smoothed, &clean);
    // The noise as recorded: 0.3 mm per coordinate, 2° per axis.
    assert!((0.4..0.6).contains(&mm_noisy), "{mm_noisy}");
    assert!((2.5..3.5).contains(&deg_noisy), "{deg_noisy}");
    assert!(
        mm_smooth < mm_noisy / 3.0,
        "{mm_smooth} mm against {mm_noisy}"
    );
    assert!(
        deg_smooth < deg_noisy / 3.0,
        "{deg_smooth} deg against {deg_noisy}"
    );
    // Without noise the motion passes (its turning orientation is not
    // linear in the chart, so not exactly), ends included: smoothing does
    // not pull a demo's start or end inwards.
    let (mm_clean, deg_clean) = pose_errors(&ncds_train::smooth::smooth(&clean, 0.01), &clean);
    assert!(
        mm_clean < 0.01 && deg_clean < 0.01,
        "{mm_clean} mm, {deg_clean} deg"
    );
    let ends = |d: &ncds_train::data::Dataset| ncds_train::data::Dataset {
        demos: d
            .demos
            .iter()
            .map(|d| ncds_train::data::Demo {
                t: vec![d.t[0], d.t[d.t.len() - 1]],
                x: vec![d.x[0].clone(), d.x[d.x.len() - 1].clone()],
            })
            .collect(),
        ..d.clone()
    };
    let (mm_ends, deg_ends) = pose_errors(
        &ends(&ncds_train::smooth::smooth(&clean, 0.01)),
        &ends(&clean),
    );
    assert!(
        mm_ends < 0.01 && deg_ends < 0.01,
        "{mm_ends} mm, {deg_ends} deg"
    );
    // The CLI smooths pose sets: the model differs from the unsmoothed one.
    let csv = tmp("noisy-pose.csv");
    std::fs::write(&csv, dense_pose_csv(0.3, 2.0)).unwrap();
    let (plain, smooth) = (tmp("plain.ncds"), tmp("smooth.ncds"));
    let flags = ["--epochs", "1", "--fit-retries", "0", "--quiet"];
    let warned = run_ok_stderr(train_csv(&csv, &plain).args(flags));
    for part in ["demo 1 of 2 has sample noise", "--smooth 0.010 "] {
        assert!(warned.contains(part), "{part}: {warned}");
    }
    let quiet = run_ok_stderr(
        train_csv(&csv, &smooth)
            .args(flags)
            .args(["--smooth", "0.01"]),
    );
    assert!(!quiet.contains("sample noise"), "{quiet}");
    assert_ne!(
        std::fs::read(&plain).unwrap(),
        std::fs::read(&smooth).unwrap()
    );
}

/// A random 6-D pose model of `spec` (weights rounded to f32).
fn random_pose_model_of(spec: &ncds_train::spec::ModelSpec, seed: u64) -> Vec<u8> {
    let mut t = random_model(spec, seed);
    let q = target();
    t.net.header.pose = Some(PoseSpec {
        target: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        radius: 3.0,
        rot_scale: 40.0,
    });
    t.to_blob()
}

/// A random 6-D pose model of `kind`.
fn random_pose_model(kind: ModelKind, seed: u64) -> Vec<u8> {
    random_pose_model_of(&spec(kind, 6), seed)
}

#[test]
fn the_f32_twist_matches_the_f64_twist_on_the_same_weights() {
    // The default kind, the flow-free kind, and the latent option (the
    // field on 3 of the 6 flow coordinates, the rest decaying).
    let blobs = [
        random_pose_model(ModelKind::Metric, 1),
        random_pose_model(ModelKind::Anchored, 2),
        random_pose_model(ModelKind::Metric, 3),
        random_pose_model_of(&latent_spec(6, 3, 2.0), 4),
    ];
    for (seed, blob) in (1u64..).zip(&blobs) {
        let m = load_bytes(blob, "pose").unwrap();
        let core = m.model();
        let mut s32 = vec![0.0f32; core.scratch_len::<f32>()];
        let mut s64 = vec![0.0f64; core.scratch_len::<f64>()];
        let (mut worst, mut largest) = (0.0f64, 0.0f64);
        for p in &points(3, 200, seed) {
            let r = Vector3::new(p[1], p[2], p[0]) * (2.8 / 173.3);
            let q = target() * so3::exp(&r);
            let q64 = [q.w, q.i, q.j, q.k];
            let q32 = q64.map(|v| v as f32);
            let p32 = [p[0] as f32, p[1] as f32, p[2] as f32];
            let p64 = p32.map(|v| v as f64);
            let (v32, w32) = core.pose_twist(&p32, &q32, &mut s32).unwrap();
            let (v64, w64) = core
                .pose_twist(&p64, &q32.map(|v| v as f64), &mut s64)
                .unwrap();
            for k in 0..3 {
                worst = worst
                    .max((v32[k] as f64 - v64[k]).abs())
                    .max(40.0 * (w32[k] as f64 - w64[k]).abs());
                largest = largest.max(v64[k].abs()).max(40.0 * w64[k].abs());
            }
        }
        // ω in rad/s against v in mm/s: compared at λ = 40 mm per unit.
        assert!(
            worst <= 1e-4 * largest,
            "model {seed}: {worst} of {largest}"
        );
    }
}

/// A random anchored pose model (it converges from anywhere) and a start
/// at (30, −10, 5) turned by (1, −0.5, 0.2) rad from the target
/// orientation.
fn anchored_model_and_turned_start() -> (ncds_train::deployed::Deployed, [f64; 7]) {
    let m = load_bytes(&random_pose_model(ModelKind::Anchored, 4), "pose").unwrap();
    let q = target() * so3::exp(&Vector3::new(1.0, -0.5, 0.2));
    (m, [30.0, -10.0, 5.0, q.w, q.i, q.j, q.k])
}

#[test]
fn pose_rollouts_integrate_on_so3() {
    // The rollout's orientation stays a unit quaternion, and a step is
    // q ⊗ Exp(ω Δt) with the twist at the previous pose.
    let (m, start) = anchored_model_and_turned_start();
    let traj = rollout_pose(&m, &start, 0.01, 50).unwrap();
    for w in traj.windows(2) {
        assert_rotation_step_is_the_models(&m, w, 0.01);
        let n: f64 = w[1][3..].iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-12);
    }
}

/// One rollout step `w[0] → w[1]` turned by `q ⊗ Exp(ω dt)` with the
/// model's angular velocity at `w[0]`.
fn assert_rotation_step_is_the_models(m: &ncds_train::deployed::Deployed, w: &[[f64; 7]], dt: f64) {
    let pose: Vec<f32> = w[0].iter().map(|&v| v as f32).collect();
    let tw = m.twist(&pose).unwrap();
    let q0 = UnitQuaternion::new_normalize(Quaternion::new(w[0][3], w[0][4], w[0][5], w[0][6]));
    let q1 = UnitQuaternion::new_normalize(Quaternion::new(w[1][3], w[1][4], w[1][5], w[1][6]));
    let step = so3::log(&(q0.inverse() * q1));
    let want = Vector3::new(tw[3] as f64, tw[4] as f64, tw[5] as f64) * dt;
    assert!((step - want).norm() < 1e-9, "{step} {want}");
}

#[test]
fn pose_rollouts_avoid_obstacles_with_the_position_and_keep_the_models_rotation() {
    use ncds_embedded::obstacle::{Obstacle, ObstacleSet};
    use ncds_train::pose_data::rollout_pose_avoiding;
    // The anchored kind converges from anywhere: from (30, −10, 5) to the
    // blob's target position (10, −20, −20), through a sphere on the way.
    let (m, start) = anchored_model_and_turned_start();
    let free = rollout_pose(&m, &start, 0.01, 2000).unwrap();
    let mid = free[60];
    let mut obs = ObstacleSet::new();
    obs.push(
        Obstacle::new(
            &[mid[0] as f32, mid[1] as f32, mid[2] as f32],
            &[3.0; 3],
            0.5,
            &[0.0; 3],
            0.0,
        )
        .unwrap(),
    )
    .unwrap();
    let around = rollout_pose_avoiding(&m, &obs, &start, 0.01, 2000).unwrap();
    let mut closest = f32::INFINITY;
    for (k, w) in around.windows(2).enumerate() {
        let p = [w[1][0] as f32, w[1][1] as f32, w[1][2] as f32];
        closest = closest.min(obs.min_gamma(&p));
        assert!(
            obs.min_gamma(&p) >= 1.0,
            "step {k} inside the sphere's margin"
        );
        // The angular velocity is the model's at that pose.
        assert_rotation_step_is_the_models(&m, w, 0.01);
    }
    assert!(
        closest < 1.5,
        "the path never met the sphere (min Γ {closest})"
    );
    let (a, b) = (around.last().unwrap(), free.last().unwrap());
    let gap = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
    assert!(
        gap < 0.5,
        "the detour ends {gap} mm from where the free rollout ends"
    );
}

#[test]
fn eval_measures_a_pose_model_around_obstacles_in_its_position() {
    let csv = tmp("pose-obstacles.csv");
    std::fs::write(&csv, pose_csv()).unwrap();
    let model = tmp("pose-obstacles.ncds");
    run_ok(train_csv(&csv, &model).args(["--epochs", "20", "--fit-retries", "0", "--quiet"]));
    // A sphere on demo 0's spiral, a third of the way along.
    let t = 1.0f64;
    let fade = 1.0 - t / 3.0;
    let a = 1.2 * t;
    let (x, y) = (5.0 + 40.0 * fade * a.cos(), 5.0 + 40.0 * fade * a.sin());
    let z = 2.0 + 10.0 * fade * (x / 40.0).tanh();
    let obstacles = tmp("pose-sphere.csv");
    std::fs::write(
        &obstacles,
        format!("x1,x2,x3,r1,r2,r3,margin\n{x},{y},{z},4,4,4,1\n"),
    )
    .unwrap();
    let json = tmp("pose-obstacles.json");
    let table = run_ok(
        with_obstacles(
            "eval",
            &model,
            &["--csv", csv.to_str().unwrap()],
            &obstacles,
        )
        .arg("--json")
        .arg(&json),
    );
    assert!(
        table.contains("a pose model: the obstacles are in its position"),
        "{table}"
    );
    let j = read_json(&json);
    let o = &j["obstacles"];
    assert_eq!(o["starts"], 3 + 20);
    assert!(o["min_gamma"].as_f64().unwrap() >= 1.0, "{o}");
    assert!(
        o["min_gamma"].as_f64().unwrap() < 2.0,
        "the rollouts never met the sphere: {o}"
    );
    assert_eq!(o["entered"], 0);
    // The figure draws the sphere and the rollouts around it.
    let png = tmp("pose-obstacles.png");
    run_ok(
        with_obstacles(
            "plot",
            &model,
            &["--csv", csv.to_str().unwrap()],
            &obstacles,
        )
        .arg("-o")
        .arg(&png),
    );
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
    // A 2-D obstacle file is refused: a pose model's obstacles are 3-D.
    let flat = tmp("pose-flat.csv");
    std::fs::write(&flat, "x1,x2,r1,r2,margin\n0,0,1,1,0\n").unwrap();
    let err = run_err(&mut with_obstacles(
        "eval",
        &model,
        &["--csv", csv.to_str().unwrap()],
        &flat,
    ));
    assert!(err.contains("missing column `x3`"), "{err}");
    // The same model with its weights times 1e30 overflows: its rollouts
    // neither reach the target nor read as clear of the sphere.
    let overflow = tmp("pose-overflow.ncds");
    std::fs::write(
        &overflow,
        scaled_weights(&std::fs::read(&model).unwrap(), 1e30),
    )
    .unwrap();
    let json = tmp("pose-overflow.json");
    run_ok(
        with_obstacles(
            "eval",
            &overflow,
            &["--csv", csv.to_str().unwrap()],
            &obstacles,
        )
        .arg("--json")
        .arg(&json),
    );
    let j = read_json(&json);
    let o = &j["obstacles"];
    assert_eq!(o["reached"], 0, "{o}");
    assert_eq!(o["entered"], o["starts"], "{o}");
    assert!(o["min_gamma"].is_null(), "NaN is null in the JSON: {o}");
    assert!(o["dtwd_point_mean"].is_null(), "{o}");
    // `rollout` writes its NaN poses and says where they start.
    let starts = tmp("pose-overflow-starts.csv");
    let first = pose_csv()
        .lines()
        .nth(1)
        .unwrap()
        .splitn(3, ',')
        .nth(2)
        .unwrap()
        .to_string();
    std::fs::write(&starts, format!("x,y,z,qw,qx,qy,qz\n{first}\n")).unwrap();
    let out = tmp("pose-overflow-rollout.csv");
    let stderr = run_ok_stderr(&mut rollout_cmd(
        &overflow,
        &starts,
        &["--steps", "20"],
        &out,
    ));
    assert!(
        stderr.contains(
            "1 of 1 rollouts leave the finite numbers (the first: start 0 at t = 0.02 s)"
        ),
        "{stderr}"
    );
    let rows = std::fs::read_to_string(&out).unwrap();
    assert_eq!(rows.lines().count(), 1 + 21);
    assert!(rows.lines().last().unwrap().contains("NaN"), "{rows}");
}

/// `inspect`'s lines of `model` but its `file` and `training` lines (the
/// path it was read from and the path of its demonstrations).
fn structure_and_weights(model: &std::path::Path) -> Vec<String> {
    run_ok(bin().arg("inspect").arg(model))
        .lines()
        .filter(|l| !l.starts_with("file ") && !l.starts_with("training "))
        .map(str::to_owned)
        .collect()
}

#[test]
fn suite_trains_pose_demos_as_train_does_the_m4f_preset_and_the_latent_option() {
    let csv = tmp("suite-pose.csv");
    std::fs::write(&csv, pose_csv()).unwrap();
    let out = tmp("suite-pose");
    let _ = std::fs::remove_dir_all(&out);
    run_ok(
        bin()
            .arg("suite")
            .arg("--csv")
            .arg(&csv)
            .args([
                "--kinds",
                "m4f-1khz,latent",
                "--seeds",
                "1",
                "--epochs",
                "2",
                "-o",
            ])
            .arg(&out),
    );
    for (kind, flags) in [
        ("m4f-1khz", ["--preset", "m4f-1khz"]),
        ("latent", ["--latent", "2"]),
    ] {
        let trained = tmp(&format!("train-{kind}.ncds"));
        run_ok(
            train_csv(&csv, &trained)
                .args(flags)
                .args(["--epochs", "2", "--seed", "0", "--quiet"]),
        );
        let job = out.join(format!("models/suite-pose-{kind}-s0.ncds"));
        let (a, b) = (structure_and_weights(&job), structure_and_weights(&trained));
        assert_eq!(a, b, "suite's {kind} job against train {flags:?}");
        assert!(a.iter().any(|l| l.starts_with("payload crc32")), "{a:?}");
    }
    let preset = structure_and_weights(&out.join("models/suite-pose-m4f-1khz-s0.ncds"));
    assert!(
        preset
            .iter()
            .any(|l| l.starts_with("flow            5 affine couplings")),
        "{preset:?}"
    );
}
