//! `ncds-train eval`: the metrics of a model against LASA demonstrations.

use super::demo_args::DemoSet;
use crate::obstacles::read_obstacles;
use crate::units::Lengths;
use crate::{avoid, deployed, eval};
use anyhow::{bail, Result};
use std::fmt::Write as _;
use std::path::PathBuf;

/// The arguments of `eval`.
#[derive(clap::Args)]
pub struct EvalArgs {
    /// The weight blob (`train -o`).
    model: PathBuf,
    #[command(flatten)]
    demos: DemoSet,
    /// Also write every figure of the report as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also roll out around the obstacles of this CSV (`x1..xD,r1..rD,margin`,
    /// optionally `v1..vD,yaw_deg`) and measure the modulated field.
    #[arg(long)]
    obstacles: Option<PathBuf>,
}

/// The JSON `eval --json` writes: the report, and the obstacle block when
/// `--obstacles` is given.
#[derive(serde::Serialize)]
struct EvalJson<'a> {
    #[serde(flatten)]
    report: &'a eval::Report,
    #[serde(skip_serializing_if = "Option::is_none")]
    obstacles: Option<&'a avoid::ObstacleReport>,
}

/// Prints the metrics table (and writes the report as JSON).
pub fn run(a: EvalArgs) -> Result<()> {
    if let Some(p) = &a.json {
        ncds_output::check_writable(p)?;
    }
    let m = deployed::load(&a.model)?;
    let ds = a.demos.load(m.dim())?;
    let ds = match (m.header().pose, ds.pose) {
        (Some(spec), Some(_)) => crate::pose_data::with_spec(ds, spec),
        (None, None) => ds,
        (Some(_), None) => bail!(
            "{} is a pose model: evaluate it on pose demonstrations (`demo,t,x,y,z,qw,qx,qy,qz`)",
            a.model.display()
        ),
        (None, Some(_)) => bail!(
            "{} is not a pose model, and the demonstrations are poses",
            a.model.display()
        ),
    };
    let pose = m.header().pose.is_some();
    let obstacles = match &a.obstacles {
        Some(p) => Some(read_obstacles(p, if pose { 3 } else { m.dim() })?),
        None => None,
    };
    let r = eval::evaluate(&m, &ds);
    let lengths = Lengths::of(&ds);
    print!("{}", eval_table(&r, &lengths, m.header().latent.is_some()));
    let avoidance = obstacles.as_ref().map(|o| {
        if pose {
            avoid::evaluate_pose(&m, &ds, o)
        } else {
            avoid::evaluate(&m, &ds, o)
        }
    });
    if let Some(o) = &avoidance {
        print!("{}", obstacle_table(o, &lengths, pose));
    }
    if let Some(p) = &a.json {
        let j = EvalJson {
            report: &r,
            obstacles: avoidance.as_ref(),
        };
        ncds_output::write_atomic(p, serde_json::to_string_pretty(&j)?.as_bytes())?;
    }
    Ok(())
}

/// The obstacle block of `eval --obstacles`.
fn obstacle_table(o: &avoid::ObstacleReport, l: &Lengths, pose: bool) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "obstacles                      {} ({} rollouts: demo starts and {} random starts outside them)",
        o.obstacles,
        o.starts,
        avoid::RANDOM_STARTS
    );
    let _ = writeln!(
        s,
        "  reaching the target          {} of {}; stalled {}",
        o.reached,
        o.starts,
        o.stalled.len()
    );
    for st in &o.stalled {
        let _ = writeln!(
            s,
            "    stalled: {} ends {} from the target at Gamma {:.4}{}",
            st.start,
            l.len(st.distance, 3),
            st.gamma,
            if st.gamma < 1.05 {
                " (on a surface: a saddle)"
            } else {
                ""
            }
        );
    }
    let _ = writeln!(
        s,
        "  inside an obstacle           {} rollouts (inside a margin: {}); min Gamma {:.4} with margin, {:.4} without",
        o.entered, o.entered_margin, o.min_gamma, o.min_gamma_without_margin
    );
    let _ = writeln!(
        s,
        "  DTWD around them (per point) {} from the demo starts",
        l.len(o.dtwd_point_mean, 3)
    );
    if pose {
        let _ = writeln!(s, "  (a pose model: the obstacles are in its position; reached means within 1 % and 1 deg)");
        return s;
    }
    let _ = writeln!(
        s,
        "  contraction where modulated  {:.1} % of {} points >= 0{} (without obstacles {:.1} %{}); max eig sym(J) {:+.3} 1/s at {:?}",
        100.0 * o.modulated_frac_nonneg,
        o.modulated_points,
        non_finite_note(o.modulated_non_finite),
        100.0 * o.nominal_frac_nonneg,
        non_finite_note(o.nominal_non_finite),
        o.modulated_max_eig,
        o.modulated_max_eig_at.iter().map(|v| (v * 1000.0).round() / 1000.0).collect::<Vec<_>>()
    );
    if let (Some(frac), Some(rate)) = (o.v_increasing_frac, o.v_rate_max) {
        let _ = writeln!(
            s,
            "  V = |psi(x)-psi(x*)|^2        grows at {:.1} % of those points under modulation; max dV/dt / V {rate:+.3} 1/s",
            100.0 * frac
        );
    }
    if o.saddles_searched {
        let _ = writeln!(
            s,
            "  saddles on the surfaces      {} (where the flow points at a centre)",
            o.saddles.len()
        );
    }
    for sd in &o.saddles {
        let _ = writeln!(
            s,
            "    obstacle {} at ({}, {}): unstable eigenvalue {:+.3} 1/s; a start on its stable manifold ({}, {}) dwells {:.2} s there, ends {} from the target{}",
            sd.obstacle, l.num(sd.at[0], 3), l.num(sd.at[1], 3), sd.max_eig, l.num(sd.start[0], 3), l.num(sd.start[1], 3), sd.dwell_s, l.len(sd.start_distance, 3),
            if sd.start_distance > o.reach_tolerance { " (stalled)" } else { "" }
        );
    }
    s
}

/// How many of a contraction line's points have a non-finite Jacobian
/// (counted among those `>= 0`); empty when there are none.
fn non_finite_note(non_finite: usize) -> String {
    match non_finite {
        0 => String::new(),
        n => format!(", {n} of them with a non-finite Jacobian"),
    }
}

/// The metrics as the terminal shows them.
fn eval_table(r: &eval::Report, l: &Lengths, latent: bool) -> String {
    let u = l.suffix();
    let mut s = String::new();
    let _ = writeln!(s, "model kind                     {}", r.kind);
    let _ = writeln!(s, "data                           {}", r.source);
    let _ = writeln!(
        s,
        "DTWD (paper, sum)              {} ± {}  ({} points per trajectory)",
        l.num(r.dtwd_mean, 1),
        l.len(r.dtwd_std, 1),
        r.dtwd_points
    );
    let _ = writeln!(
        s,
        "DTWD (per-point mean)          {} ± {}",
        l.num(r.dtwd_point_mean, 3),
        l.len(r.dtwd_point_std, 3)
    );
    let _ = writeln!(
        s,
        "RMSE at matched time           {} (mean over demos)",
        l.len(r.rmse_mean, 3)
    );
    let _ = writeln!(
        s,
        "discrete Frechet distance      {} (mean over demos)",
        l.len(r.frechet_mean, 3)
    );
    let _ = writeln!(
        s,
        "distance to target at demo end {} (mean over demos)",
        l.len(r.final_dist_mean, 3)
    );
    let _ = writeln!(
        s,
        "distance after 3x duration     {} (max over demo, random and corner starts)",
        l.len(r.dist_after_3t_max, 4)
    );
    let _ = writeln!(
        s,
        "  the same at 1 ms steps        {} (the firmware's 1 kHz loop)",
        l.len(r.dist_after_3t_max_1ms, 4)
    );
    let _ = writeln!(
        s,
        "reaching the target            {:.0} % of those starts (within 1 % of the data's scale)",
        100.0 * r.reach_frac
    );
    if let Some(p) = &r.pose {
        let _ = writeln!(
            s,
            "pose: position DTWD per point  {} (rollouts on SO(3) from the demo starts)",
            l.len(p.position_dtwd_point_mean, 3)
        );
        let _ = writeln!(
            s,
            "pose: rotation error           {:.2} deg mean, {:.2} max (geodesic, matched samples)",
            p.rotation_error_deg_mean, p.rotation_error_deg_max
        );
        let _ = writeln!(
            s,
            "pose: after 3x duration        {} and {:.4} deg from the target at most (demo starts and {} random poses up to {:.0} deg away)",
            l.len(p.final_position_max, 4), p.final_angle_deg_max, crate::pose_data::RANDOM_POSES, p.random_max_angle_deg
        );
    }
    let o = &r.ood;
    let _ = writeln!(
        s,
        "out-of-distribution starts     {:.0} % of {} reach it; outside the margin box by {} median, {} max; path / straight line {:.2} median, {:.2} max",
        100.0 * o.reach_frac,
        o.starts,
        l.len(o.excursion_median, 1),
        l.num(o.excursion_max, 1),
        o.path_ratio_median,
        o.path_ratio_max
    );
    let _ = writeln!(
        s,
        "|f(target)|                    {:.3e}{u}/s",
        r.f_at_target
    );
    let _ = writeln!(
        s,
        "contraction, margin box        max eig sym(J) {:+.3} 1/s, {:.1} % of {} points >= 0{}",
        r.contraction_box.max_eig,
        100.0 * r.contraction_box.frac_nonneg,
        r.contraction_box.points,
        non_finite_note(r.contraction_box.non_finite)
    );
    let _ = writeln!(
        s,
        "contraction, on demos          max eig sym(J) {:+.3} 1/s, {:.1} % of {} points >= 0{}",
        r.contraction_demos.max_eig,
        100.0 * r.contraction_demos.frac_nonneg,
        r.contraction_demos.points,
        non_finite_note(r.contraction_demos.non_finite)
    );
    let _ = writeln!(
        s,
        "f32 against f64                max |f32 - f64| {:.3e}{u}/s, {:.1e} of max |f| ({} points: margin box and demos)",
        r.f32_parity.err_max,
        r.f32_parity.relative(),
        r.f32_parity.points
    );
    match r.speed_limit {
        Some(limit) => {
            let _ = writeln!(
                s,
                "speed limit                    {}/s; f(x) above it on {:.1} % of the margin box (fastest {}/s), scaled down to it there",
                l.len(limit, 1),
                100.0 * r.speed_limited_frac,
                l.len(r.speed_max_free, 1)
            );
        }
        None => {
            let _ = writeln!(
                s,
                "speed limit                    none; fastest f(x) on the margin box {}/s",
                l.len(r.speed_max_free, 1)
            );
        }
    }
    if let Some(v) = r.v_rate_max {
        let _ = writeln!(
            s,
            "dV/dt / V                      max {v:+.3} 1/s on grid and demos (theorem: <= {:+.3}{}{})",
            r.v_rate_bound,
            if latent { ", -2 min(eps, k)" } else { ", -2 eps" },
            if r.speed_limit.is_some() { "; of f before the speed limit, which scales it by limit/|f| where it acts" } else { "" }
        );
    }
    if let Some(v) = r.v_max_increase {
        let _ = writeln!(
            s,
            "V = |psi(x)-psi(x*)|^2          largest step change {v:+.3e} (<= 0: decreasing)"
        );
    }
    let marks: Vec<String> = r
        .nearby_mean_dist
        .iter()
        .map(|(t, d)| {
            if (0.1..1e6).contains(&r.nearby_delta) {
                format!("{d:.3} @ {t:.1} s")
            } else {
                format!("{d:.3e} @ {t:.1} s")
            }
        })
        .collect();
    let _ = writeln!(
        s,
        "nearby rollouts ({}{u} apart)   mean distance {}; decreasing at every step: {}",
        if r.nearby_delta == 1.0 {
            "1".to_string()
        } else {
            format!("{:.3e}", r.nearby_delta)
        },
        marks.join(", "),
        if r.nearby_monotone { "yes" } else { "no" }
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_contraction_line_names_its_non_finite_points_only_when_there_are_some() {
        assert_eq!(non_finite_note(0), "");
        assert_eq!(non_finite_note(3), ", 3 of them with a non-finite Jacobian");
    }
}
