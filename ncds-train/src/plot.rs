//! The LASA figure: streamlines of the deployed field over the 50 % margin
//! box, the demonstrations, rollouts from the demo starts and the box
//! corners, and optionally other trajectories (e.g. the CAN closed loop).
//! 2-D models only.

use std::path::Path;

use anyhow::{bail, Context, Result};
use plotters::prelude::*;

use crate::data::{read_points_csv, Dataset};
use crate::deployed::{rollout, Deployed};

/// Standard places of a TrueType font for labels (`NCDS_FONT` overrides).
const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers a font for labels; `false` if none was found (the plot is then
/// drawn without text).
fn register_font() -> bool {
    let candidates = std::env::var("NCDS_FONT")
        .ok()
        .into_iter()
        .chain(FONT_PATHS.iter().map(|s| s.to_string()));
    for path in candidates {
        if let Ok(bytes) = std::fs::read(&path) {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                return true;
            }
        }
    }
    false
}

/// What to draw besides the field and the demos.
pub struct Overlay<'a> {
    /// Trajectories to draw on top (`start → states`).
    pub trajectories: &'a [Vec<Vec<f64>>],
    /// Their legend label.
    pub label: &'a str,
}

/// Streamline seeds per axis.
const SEEDS: usize = 18;
/// Points per streamline.
const STREAM_STEPS: usize = 60;

fn streamline(m: &Deployed, seed: [f64; 2], step_len: f64) -> Vec<(f64, f64)> {
    let mut x = seed;
    let mut line = vec![(x[0], x[1])];
    for _ in 0..STREAM_STEPS {
        let v = m.velocity(&[x[0] as f32, x[1] as f32]);
        let speed = ((v[0] as f64).powi(2) + (v[1] as f64).powi(2)).sqrt();
        if !speed.is_finite() || speed < 1e-9 {
            break;
        }
        x = [
            x[0] + step_len * v[0] as f64 / speed,
            x[1] + step_len * v[1] as f64 / speed,
        ];
        line.push((x[0], x[1]));
    }
    line
}

/// Draws the figure into `out` (PNG, 900×900).
pub fn plot(m: &Deployed, ds: &Dataset, overlay: Option<Overlay>, out: &Path) -> Result<()> {
    if m.dim() != 2 || ds.dim() != 2 {
        bail!(
            "plot draws 2-D models only (model D = {}, data D = {})",
            m.dim(),
            ds.dim()
        );
    }
    let labels = register_font();
    if !labels {
        eprintln!("ncds-train: no TrueType font found (set NCDS_FONT or install fonts-dejavu-core); drawing without labels");
    }
    let (lo, hi) = ds.margin_box(0.5);
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let c = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let (x0, x1, y0, y1) = (
        c[0] - span / 2.0,
        c[0] + span / 2.0,
        c[1] - span / 2.0,
        c[1] + span / 2.0,
    );

    const SIDE: u32 = 900;
    let mut pixels = vec![0u8; (SIDE * SIDE * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (SIDE, SIDE)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut builder = ChartBuilder::on(&root);
        builder.margin(12);
        if labels {
            builder
                .caption(
                    format!("{} — {}", ds.source, m.header().kind.name()),
                    ("sans-serif", 22),
                )
                .x_label_area_size(36)
                .y_label_area_size(48);
        }
        let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1)?;
        if labels {
            chart
                .configure_mesh()
                .x_desc(format!("x1 [{}]", ds.unit))
                .y_desc(format!("x2 [{}]", ds.unit))
                .light_line_style(WHITE)
                .draw()?;
        }
        let stream = RGBColor(170, 190, 215);
        for i in 0..SEEDS {
            for j in 0..SEEDS {
                let seed = [
                    x0 + (i as f64 + 0.5) / SEEDS as f64 * span,
                    y0 + (j as f64 + 0.5) / SEEDS as f64 * span,
                ];
                let line = streamline(m, seed, span / 300.0);
                chart.draw_series(std::iter::once(PathElement::new(
                    line,
                    stream.stroke_width(1),
                )))?;
            }
        }
        let demo_color = RGBColor(40, 40, 40);
        for (k, d) in ds.demos.iter().enumerate() {
            let s = chart.draw_series(std::iter::once(PathElement::new(
                d.x.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>(),
                demo_color.stroke_width(3),
            )))?;
            if k == 0 && labels {
                s.label("demonstrations").legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], demo_color.stroke_width(3))
                });
            }
        }
        let horizon = 3.0 * ds.longest_duration();
        let dt = 0.02;
        let steps = (horizon / dt).ceil() as usize;
        let mut starts: Vec<Vec<f64>> = ds.demos.iter().map(|d| d.x[0].clone()).collect();
        for cx in [x0, x1] {
            for cy in [y0, y1] {
                starts.push(vec![cx, cy]);
            }
        }
        let roll = RGBColor(210, 40, 40);
        for (k, s) in starts.iter().enumerate() {
            let traj = rollout(m, s, dt, steps);
            let series = chart.draw_series(std::iter::once(PathElement::new(
                traj.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>(),
                roll.stroke_width(2),
            )))?;
            if k == 0 && labels {
                series
                    .label("rollouts (demo starts, corners)")
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], roll.stroke_width(2))
                    });
            }
        }
        if let Some(ov) = overlay {
            let blue = RGBColor(20, 90, 220);
            for (k, traj) in ov.trajectories.iter().enumerate() {
                let series = chart.draw_series(
                    traj.iter()
                        .step_by(4)
                        .map(|p| Circle::new((p[0], p[1]), 2, blue.filled())),
                )?;
                if k == 0 && labels {
                    series
                        .label(ov.label)
                        .legend(move |(x, y)| Circle::new((x + 10, y), 3, blue.filled()));
                }
            }
        }
        let t = ds.target();
        chart.draw_series(std::iter::once(Cross::new(
            (t[0], t[1]),
            8,
            BLACK.stroke_width(3),
        )))?;
        if labels {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 16))
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
        }
        root.present()?;
    }
    let image = image::RgbImage::from_raw(SIDE, SIDE, pixels).expect("the buffer is SIDE² RGB");
    let mut png = std::io::Cursor::new(Vec::new());
    image
        .write_to(&mut png, image::ImageFormat::Png)
        .context("cannot encode the plot as PNG")?;
    ncds_output::write_atomic(out, png.get_ref())?;
    Ok(())
}

/// Reads trajectories from a `start,t,x1..xD` CSV (as `rollout` writes and
/// the CAN robot records), one per value of `start`, in file order (the
/// checks and error messages of [`read_points_csv`]).
pub fn read_trajectories(path: &Path) -> Result<Vec<Vec<Vec<f64>>>> {
    let (starts, rows) = read_points_csv(path, Some("start"))?;
    let mut out: Vec<Vec<Vec<f64>>> = Vec::new();
    let mut last: Option<&str> = None;
    for (start, row) in starts.iter().zip(rows) {
        if last != Some(start.as_str()) {
            out.push(Vec::new());
            last = Some(start);
        }
        out.last_mut().expect("pushed").push(row[1..].to_vec());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trajectories_group_by_start_and_bad_headers_name_the_file() {
        let dir = std::env::temp_dir().join(format!("ncds-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ok = dir.join("t.csv");
        std::fs::write(&ok, "start,t,x1,x2\n0,0,1,2\n0,0.02,3,4\n1,0,5,6\n").unwrap();
        let t = read_trajectories(&ok).unwrap();
        assert_eq!(
            t,
            vec![vec![vec![1.0, 2.0], vec![3.0, 4.0]], vec![vec![5.0, 6.0]]]
        );
        let bad = dir.join("bad.csv");
        std::fs::write(&bad, "demo,t,x1,x2\n0,0,1,2\n").unwrap();
        let e = read_trajectories(&bad).unwrap_err().to_string();
        assert!(
            e.contains("bad.csv: line 1") && e.contains("start,t,x1"),
            "{e}"
        );
        std::fs::write(&bad, "start,t,x1,x2\n0,0,1,nan\n").unwrap();
        let e = read_trajectories(&bad).unwrap_err().to_string();
        assert!(e.contains("line 2, column 4"), "{e}");
    }
}
