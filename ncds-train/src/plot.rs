//! The LASA figure: streamlines of the deployed field over the 50 % margin
//! box, the demonstrations, rollouts from the demo starts and the box
//! corners, and optionally other trajectories (e.g. the CAN closed loop)
//! and obstacles (the field, streamlines and rollouts then modulated,
//! [`crate::avoid`]). 2-D models; [`crate::plot_series`] draws the others
//! coordinate by coordinate.

use std::path::Path;

use anyhow::{bail, Context, Result};
use plotters::prelude::*;

use crate::avoid;
use crate::data::{read_points_csv, Dataset};
use crate::deployed::Deployed;
use crate::units::Lengths;
use ncds_embedded::obstacle::ObstacleSet;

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

/// `x1 [mm]`, or `x1` for coordinates without a unit.
pub(crate) fn axis_label(name: &str, unit: &str) -> String {
    if unit.is_empty() {
        name.to_string()
    } else {
        format!("{name} [{unit}]")
    }
}

/// Time step (s) of the rollouts the figures draw.
pub(crate) const ROLLOUT_DT: f64 = 0.02;

/// Streamline seeds per axis.
const SEEDS: usize = 18;
/// Points per streamline.
const STREAM_STEPS: usize = 60;

fn streamline(m: &Deployed, obs: &ObstacleSet, seed: [f64; 2], step_len: f64) -> Vec<(f64, f64)> {
    let mut x = seed;
    let mut line = vec![(x[0], x[1])];
    for _ in 0..STREAM_STEPS {
        let v = avoid::velocity(m, obs, &[x[0] as f32, x[1] as f32]);
        let speed = ((v[0] as f64).powi(2) + (v[1] as f64).powi(2)).sqrt();
        // At rest: one step would take 1e8 s (relative, so any unit works).
        if !speed.is_finite() || speed < 1e-8 * step_len {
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

/// Draws the figure into `out` (PNG, 900×900), around `obstacles` (an
/// empty set: the model alone).
pub fn plot(
    m: &Deployed,
    ds: &Dataset,
    overlay: Option<Overlay>,
    obstacles: &ObstacleSet,
    out: &Path,
) -> Result<()> {
    check_2d(m, ds)?;
    let labels = fonts_or_warn();
    const SIDE: u32 = 900;
    let mut pixels = vec![0u8; (SIDE * SIDE * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (SIDE, SIDE)).into_drawing_area();
        root.fill(&WHITE)?;
        let caption = format!("{} — {}", ds.source, m.header().kind.name());
        let style = PanelStyle {
            labels,
            caption_size: 22,
            stroke: 1,
            demo: 3,
            axes: true,
        };
        draw_panel(&root, m, ds, overlay, obstacles, &caption, style)?;
        root.present()?;
    }
    write_png(SIDE, SIDE, pixels, out)
}

/// One panel of [`plot_grid`]: a model, the data it was trained on, and
/// the panel's title.
pub struct Panel<'a> {
    /// The deployed model.
    pub model: &'a Deployed,
    /// Its demonstrations.
    pub data: &'a Dataset,
    /// Title drawn above the panel.
    pub title: String,
}

/// Side of one [`plot_grid`] panel in pixels.
pub const GRID_PANEL: u32 = 320;

/// Draws `panels` in a grid of `cols` columns into `out` (PNG,
/// [`GRID_PANEL`] pixels per panel side): each panel is the [`plot`]
/// figure (streamlines, demos, rollouts) without axes or legend, like the
/// paper's LASA figure.
pub fn plot_grid(panels: &[Panel], cols: usize, out: &Path) -> Result<()> {
    if panels.is_empty() || cols == 0 {
        bail!("plot_grid: no panels to draw");
    }
    for p in panels {
        check_2d(p.model, p.data)?;
    }
    let labels = fonts_or_warn();
    let rows = panels.len().div_ceil(cols);
    let (w, h) = (GRID_PANEL * cols as u32, GRID_PANEL * rows as u32);
    let mut pixels = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let cells = root.split_evenly((rows, cols));
        let style = PanelStyle {
            labels,
            caption_size: 16,
            stroke: 1,
            demo: 2,
            axes: false,
        };
        for (cell, p) in cells.iter().zip(panels) {
            draw_panel(
                cell,
                p.model,
                p.data,
                None,
                &ObstacleSet::new(),
                &p.title,
                style,
            )?;
        }
        root.present()?;
    }
    write_png(w, h, pixels, out)
}

/// Text and line sizes of a panel.
#[derive(Clone, Copy)]
struct PanelStyle {
    labels: bool,
    caption_size: u32,
    /// Streamline width; demos are `demo` wide, rollouts one wider than streamlines.
    stroke: u32,
    demo: u32,
    /// Axes, labels and legend ([`plot`]), or title and content alone
    /// (a [`plot_grid`] panel).
    axes: bool,
}

fn check_2d(m: &Deployed, ds: &Dataset) -> Result<()> {
    if m.dim() != 2 || ds.dim() != 2 {
        bail!(
            "plot draws 2-D models only (model D = {}, data D = {})",
            m.dim(),
            ds.dim()
        );
    }
    Ok(())
}

/// Registers a TrueType font for labels, or warns that the figure has none.
pub(crate) fn fonts_or_warn() -> bool {
    let labels = register_font();
    if !labels {
        eprintln!("ncds-train: no TrueType font found (set NCDS_FONT or install fonts-dejavu-core); drawing without labels");
    }
    labels
}

/// Encodes an RGB buffer of `w`×`h` pixels as PNG into `out`, whole or not at all.
pub(crate) fn write_png(w: u32, h: u32, pixels: Vec<u8>, out: &Path) -> Result<()> {
    let image = image::RgbImage::from_raw(w, h, pixels).expect("the buffer is w·h RGB");
    let mut png = std::io::Cursor::new(Vec::new());
    image
        .write_to(&mut png, image::ImageFormat::Png)
        .context("cannot encode the plot as PNG")?;
    ncds_output::write_atomic(out, png.get_ref())?;
    Ok(())
}

type Area<'b> = DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>;

/// The square view of a data set: its 50 % margin box, widened to a square.
fn view(ds: &Dataset) -> (f64, f64, f64, f64, f64) {
    let (lo, hi) = ds.margin_box(0.5);
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let c = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    (
        c[0] - span / 2.0,
        c[0] + span / 2.0,
        c[1] - span / 2.0,
        c[1] + span / 2.0,
        span,
    )
}

/// One figure on `area`: the title, then with `style.axes` the axes and
/// legend of [`plot`], around the field, demos, rollouts and overlay.
fn draw_panel(
    area: &Area,
    m: &Deployed,
    ds: &Dataset,
    overlay: Option<Overlay>,
    obstacles: &ObstacleSet,
    caption: &str,
    style: PanelStyle,
) -> Result<()> {
    let (x0, x1, y0, y1, _) = view(ds);
    let framed = style.labels && style.axes;
    let mut builder = ChartBuilder::on(area);
    builder.margin(if style.axes { 12 } else { 4 });
    if style.labels {
        builder.caption(caption, ("sans-serif", style.caption_size));
    }
    if framed {
        builder.x_label_area_size(36).y_label_area_size(48);
    }
    let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1)?;
    if framed {
        // Plotters' own tick labels serve from a scale of 1e-5 units to
        // 1e6; outside it the ticks go scientific as `eval` does.
        let scientific = Lengths::of(ds).scientific();
        let sci = |v: &f64| format!("{v:.1e}");
        let mut mesh = chart.configure_mesh();
        mesh.x_desc(axis_label("x1", &ds.unit))
            .y_desc(axis_label("x2", &ds.unit))
            .light_line_style(WHITE);
        if scientific {
            mesh.x_label_formatter(&sci).y_label_formatter(&sci);
        }
        mesh.draw()?;
    }
    draw_content(&mut chart, m, ds, overlay, obstacles, style)?;
    if framed {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 16))
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }
    Ok(())
}

type Chart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// Streamlines, demos, rollouts from the demo starts and the view's
/// corners, the overlay and the target, with legend entries when labelled.
fn draw_content(
    chart: &mut Chart,
    m: &Deployed,
    ds: &Dataset,
    overlay: Option<Overlay>,
    obstacles: &ObstacleSet,
    style: PanelStyle,
) -> Result<()> {
    let (x0, x1, y0, y1, span) = view(ds);
    draw_obstacles(chart, obstacles, style.axes && style.labels)?;
    // Legend entries only where a legend is drawn.
    let labels = style.labels && style.axes;
    let stream = RGBColor(170, 190, 215);
    for i in 0..SEEDS {
        for j in 0..SEEDS {
            let seed = [
                x0 + (i as f64 + 0.5) / SEEDS as f64 * span,
                y0 + (j as f64 + 0.5) / SEEDS as f64 * span,
            ];
            let line = streamline(m, obstacles, seed, span / 300.0);
            chart.draw_series(std::iter::once(PathElement::new(
                line,
                stream.stroke_width(style.stroke),
            )))?;
        }
    }
    let demo_color = RGBColor(40, 40, 40);
    for (k, d) in ds.demos.iter().enumerate() {
        let s = chart.draw_series(std::iter::once(PathElement::new(
            d.x.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>(),
            demo_color.stroke_width(style.demo),
        )))?;
        if k == 0 && labels {
            s.label("demonstrations").legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], demo_color.stroke_width(3))
            });
        }
    }
    let horizon = 3.0 * ds.longest_duration();
    let dt = ROLLOUT_DT;
    let steps = (horizon / dt).ceil() as usize;
    let mut starts: Vec<Vec<f64>> = ds.demos.iter().map(|d| d.x[0].clone()).collect();
    for cx in [x0, x1] {
        for cy in [y0, y1] {
            starts.push(vec![cx, cy]);
        }
    }
    let roll = RGBColor(210, 40, 40);
    for (k, s) in starts.iter().enumerate() {
        let traj = avoid::rollout(m, obstacles, s, dt, steps).states;
        let series = chart.draw_series(std::iter::once(PathElement::new(
            traj.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>(),
            roll.stroke_width(style.stroke + 1),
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
        6,
        BLACK.stroke_width(style.stroke + 2),
    )))?;
    Ok(())
}

/// Points on the ellipse of semi-axes `axes` of obstacle `o` (centre,
/// yaw), closed.
fn ellipse_outline(o: &ncds_embedded::obstacle::Obstacle, axes: [f64; 2]) -> Vec<(f64, f64)> {
    let (c, yaw) = (o.center(), o.yaw() as f64);
    (0..=72)
        .map(|i| {
            let t = i as f64 / 72.0 * std::f64::consts::TAU;
            let (u, v) = (axes[0] * t.cos(), axes[1] * t.sin());
            (
                c[0] as f64 + u * yaw.cos() - v * yaw.sin(),
                c[1] as f64 + u * yaw.sin() + v * yaw.cos(),
            )
        })
        .collect()
}

/// The obstacles at their start position: the body filled, the margin's
/// surface (`Γ = 1`) outlined, a moving one's velocity as a 1 s arrow.
fn draw_obstacles(chart: &mut Chart, obstacles: &ObstacleSet, labels: bool) -> Result<()> {
    let body = RGBColor(176, 124, 124);
    for (k, (_, o)) in obstacles.iter().enumerate() {
        let core: Vec<f64> = o.semi_axes().map(f64::from).collect();
        let with_margin = o.axes_with_margin();
        let s = chart.draw_series(std::iter::once(Polygon::new(
            ellipse_outline(o, [core[0], core[1]]),
            body.mix(0.8).filled(),
        )))?;
        if k == 0 && labels {
            s.label("obstacles (margin dashed)")
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], body.filled()));
        }
        let outline = ellipse_outline(o, [with_margin[0] as f64, with_margin[1] as f64]);
        chart.draw_series(
            outline
                .chunks(2)
                .filter(|p| p.len() == 2)
                .map(|p| PathElement::new(vec![p[0], p[1]], BLACK.stroke_width(1))),
        )?;
        let (c, v) = (o.center(), o.velocity());
        if v.iter().any(|&vk| vk != 0.0) {
            chart.draw_series(std::iter::once(PathElement::new(
                vec![
                    (c[0] as f64, c[1] as f64),
                    ((c[0] + v[0]) as f64, (c[1] + v[1]) as f64),
                ],
                BLACK.stroke_width(2),
            )))?;
        }
    }
    Ok(())
}

/// Reads trajectories from a `start,t,x1..xD` CSV (as `rollout` writes and
/// the CAN robot records), one per value of `start`, in file order (the
/// checks and error messages of [`read_points_csv`]).
pub fn read_trajectories(path: &Path) -> Result<Vec<Vec<Vec<f64>>>> {
    Ok(read_timed_trajectories(path)?
        .into_iter()
        .map(|t| t.into_iter().map(|(_, x)| x).collect())
        .collect())
}

/// [`read_trajectories`] with each state's time `t`.
pub fn read_timed_trajectories(path: &Path) -> Result<Vec<crate::plot_series::Timed>> {
    let (starts, rows) = read_points_csv(path, Some("start"))?;
    let mut out: Vec<crate::plot_series::Timed> = Vec::new();
    let mut last: Option<&str> = None;
    for (start, row) in starts.iter().zip(rows) {
        if last != Some(start.as_str()) {
            out.push(Vec::new());
            last = Some(start);
        }
        out.last_mut()
            .expect("pushed")
            .push((row[0], row[1..].to_vec()));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_has_one_panel_per_model_and_draws_each() {
        let data = concat!(env!("CARGO_MANIFEST_DIR"), "/../ncds-embedded/tests/data");
        let m = crate::deployed::load(Path::new(&format!("{data}/example.ncds"))).unwrap();
        let ds = crate::data::load_csv(Path::new(&format!("{data}/spirals.csv"))).unwrap();
        let panels: Vec<Panel> = (0..7)
            .map(|k| Panel {
                model: &m,
                data: &ds,
                title: format!("panel {k}"),
            })
            .collect();
        let out = std::env::temp_dir().join(format!("ncds-grid-{}.png", std::process::id()));
        plot_grid(&panels, 6, &out).unwrap();
        let img = image::open(&out).unwrap().to_rgb8();
        std::fs::remove_file(&out).unwrap();
        // Seven panels in rows of six: two rows, the last five cells empty.
        assert_eq!(img.dimensions(), (6 * GRID_PANEL, 2 * GRID_PANEL));
        let drawn = |cx: u32, cy: u32| {
            let mut dark = 0;
            for y in cy * GRID_PANEL..(cy + 1) * GRID_PANEL {
                for x in cx * GRID_PANEL..(cx + 1) * GRID_PANEL {
                    let p = img.get_pixel(x, y).0;
                    // demonstration strokes (dark grey) and rollouts (red)
                    if p == [40, 40, 40] || p == [210, 40, 40] {
                        dark += 1;
                    }
                }
            }
            dark
        };
        for k in 0..7 {
            assert!(drawn(k % 6, k / 6) > 200, "panel {k} is empty");
        }
        assert_eq!(drawn(1, 1), 0, "a cell without a model stays blank");
        assert!(plot_grid(&[], 6, &out).is_err());
    }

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
