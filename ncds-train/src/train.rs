//! Training: Adam on the velocity loss, both cores, deterministic.

use crate::data::Dataset;
use crate::net::Net;
use crate::spec::ModelSpec;
use ncds_embedded::blob::{Header, TrainMeta};
use ndarray::Array2;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use std::time::Instant;

/// Default epochs.
pub const DEFAULT_EPOCHS: usize = 300;
/// Default downsampling factor.
pub const DEFAULT_DOWNSAMPLE: usize = 4;

/// Training settings.
#[derive(Clone, Debug)]
pub struct TrainConfig {
    /// Seed: same seed, same data, same blob, byte for byte.
    pub seed: u64,
    /// Passes over the data.
    pub epochs: usize,
    /// Minibatch size.
    pub batch: usize,
    /// Peak learning rate (cosine-decayed to 1 % of it).
    pub lr: f64,
    /// Gradient-norm clip.
    pub clip: f64,
    /// Keep every `downsample`-th sample.
    pub downsample: usize,
    /// Show a progress bar.
    pub progress: bool,
    /// Which loss.
    pub loss: Loss,
}

/// The training loss.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Loss {
    /// `‖x_{t+1} − (x_t + Δt f(x_t))‖² / Δt²`: the paper's one-step loss,
    /// i.e. the squared error against forward-difference velocities.
    #[default]
    Step,
    /// Velocity MSE against central-difference velocities
    /// `(x_{t+1} − x_{t−1}) / (t_{t+1} − t_{t−1})` (forward/backward at the ends).
    Velocity,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            epochs: DEFAULT_EPOCHS,
            batch: 128,
            lr: 5e-3,
            clip: 1.0,
            downsample: DEFAULT_DOWNSAMPLE,
            progress: true,
            loss: Loss::Step,
        }
    }
}

/// A trained model: header (normalization, bounds, metadata) and `f64` parameters.
#[derive(Clone, Debug)]
pub struct Trained {
    /// The network structure.
    pub net: Net,
    /// Best parameters seen.
    pub params: Vec<f64>,
    /// Wall time of training (s); not stored in the blob.
    pub seconds: f64,
}

/// Training pairs in model coordinates: states and velocity targets, plus
/// the target itself (each demo's last sample) with zero velocity. With
/// [`Loss::Step`] the targets are forward differences `(x_{t+1} − x_t)/Δt`
/// (the step loss `‖x_{t+1} − x_t − Δt f(x_t)‖²` divided by `Δt²`); with
/// [`Loss::Velocity`] central differences.
pub fn training_pairs(
    ds: &Dataset,
    scale: f64,
    shift: &[f64],
    loss: Loss,
) -> (Array2<f64>, Array2<f64>) {
    let d = ds.dim();
    let mut xs = Vec::new();
    let mut vs = Vec::new();
    for demo in &ds.demos {
        let n = demo.x.len();
        for i in 0..n {
            let x: Vec<f64> = (0..d).map(|k| (demo.x[i][k] - shift[k]) / scale).collect();
            let (a, b) = match loss {
                _ if i + 1 == n => (i, i),
                Loss::Step => (i, i + 1),
                Loss::Velocity => (i.saturating_sub(1), i + 1),
            };
            let v: Vec<f64> = if a == b {
                vec![0.0; d]
            } else {
                let dt = demo.t[b] - demo.t[a];
                (0..d)
                    .map(|k| (demo.x[b][k] - demo.x[a][k]) / scale / dt)
                    .collect()
            };
            xs.extend(x);
            vs.extend(v);
        }
    }
    let n = xs.len() / d;
    (
        Array2::from_shape_vec((n, d), xs).expect("shape"),
        Array2::from_shape_vec((n, d), vs).expect("shape"),
    )
}

/// The header for a dataset: isotropic normalization (shift = target, scale =
/// largest coordinate deviation from it), bounds = bounding box with its full
/// extent added on every side.
pub fn dataset_header(spec: &ModelSpec, ds: &Dataset) -> Header {
    let mut h = spec.header();
    let target = ds.target();
    let mut scale = 0.0f64;
    for demo in &ds.demos {
        for x in &demo.x {
            for k in 0..x.len() {
                scale = scale.max((x[k] - target[k]).abs());
            }
        }
    }
    let (lo, hi) = ds.margin_box(1.0);
    h.scale = scale.max(1e-9) as f32;
    h.shift = target.iter().map(|&v| v as f32).collect();
    h.bounds_lo = lo.iter().map(|&v| v as f32).collect();
    h.bounds_hi = hi.iter().map(|&v| v as f32).collect();
    h.unit = heapless::String::try_from(ds.unit.as_str()).unwrap_or_default();
    h.meta.source =
        heapless::String::try_from(&ds.source[..ds.source.len().min(64)]).unwrap_or_default();
    h
}

fn add_into(a: &mut [f64], b: &[f64]) {
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
}

/// Trains `spec` on `ds` (already preprocessed).
pub fn train(spec: &ModelSpec, ds: &Dataset, cfg: &TrainConfig) -> Trained {
    let start = Instant::now();
    let header = dataset_header(spec, ds);
    let shift: Vec<f64> = header.shift.iter().map(|&v| v as f64).collect();
    let (x, v) = training_pairs(ds, header.scale as f64, &shift, cfg.loss);
    let net = Net::new(header);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut p = net.init(&mut rng);
    let np = p.len();
    let (mut m1, mut m2) = (vec![0.0; np], vec![0.0; np]);
    let (b1, b2, adam_eps) = (0.9, 0.999, 1e-8);
    let n = x.nrows();
    let batch = cfg.batch.min(n).max(2);
    let steps_per_epoch = n.div_ceil(batch);
    let total = (cfg.epochs * steps_per_epoch).max(1);
    let mut order: Vec<usize> = (0..n).collect();
    let mut best = (f64::INFINITY, p.clone());
    let bar = if cfg.progress {
        let b = indicatif::ProgressBar::new(cfg.epochs as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} epochs  loss {msg}  eta {eta}",
            )
            .expect("template"),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut step = 0usize;
    for _epoch in 0..cfg.epochs {
        order.shuffle(&mut rng);
        let mut epoch_loss = 0.0;
        let epoch_params = p.clone();
        for chunk in order.chunks(batch) {
            let half = chunk.len() / 2;
            let (ia, ib) = chunk.split_at(half.max(1));
            let frac_a = ia.len() as f64 / chunk.len() as f64;
            let part = |idx: &[usize], w: f64| {
                let mut g = vec![0.0; np];
                if idx.is_empty() {
                    return (0.0, g);
                }
                let xb = x.select(ndarray::Axis(0), idx);
                let vb = v.select(ndarray::Axis(0), idx);
                let l = net.loss_and_grad(&p, xb.view(), vb.view(), w, &mut g);
                (l * w, g)
            };
            let ((la, mut ga), (lb, gb)) =
                rayon::join(|| part(ia, frac_a), || part(ib, 1.0 - frac_a));
            add_into(&mut ga, &gb);
            epoch_loss += (la + lb) * chunk.len() as f64 / n as f64;
            let norm = ga.iter().map(|g| g * g).sum::<f64>().sqrt();
            let clip = if norm > cfg.clip {
                cfg.clip / norm
            } else {
                1.0
            };
            step += 1;
            let progress = step as f64 / total as f64;
            let lr = cfg.lr * (0.01 + 0.99 * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos()));
            let (c1, c2) = (1.0 - b1f(b1, step), 1.0 - b1f(b2, step));
            for k in 0..np {
                let g = ga[k] * clip;
                m1[k] = b1 * m1[k] + (1.0 - b1) * g;
                m2[k] = b2 * m2[k] + (1.0 - b2) * g * g;
                p[k] -= lr * (m1[k] / c1) / ((m2[k] / c2).sqrt() + adam_eps);
            }
        }
        // The epoch loss is measured along the way, so it belongs to the
        // parameters at the epoch's start (approximately); keep those.
        if epoch_loss.is_finite() && epoch_loss < best.0 {
            best = (epoch_loss, epoch_params);
        }
        bar.set_message(format!("{epoch_loss:.3e}"));
        bar.inc(1);
    }
    bar.finish_and_clear();
    // Score the final parameters exactly too.
    let final_loss = net.loss_and_grad(&p, x.view(), v.view(), 1.0, &mut vec![0.0; np]);
    if final_loss.is_finite() && final_loss <= best.0 {
        best = (final_loss, p);
    }
    let mut net = net;
    net.header.meta = TrainMeta {
        seed: cfg.seed,
        epochs: cfg.epochs as u32,
        loss: best.0 as f32,
        source: net.header.meta.source.clone(),
    };
    Trained {
        net,
        params: best.1,
        seconds: start.elapsed().as_secs_f64(),
    }
}

fn b1f(b: f64, step: usize) -> f64 {
    b.powi(step as i32)
}

impl Trained {
    /// The blob bytes: header plus the parameters rounded to `f32`.
    pub fn to_blob(&self) -> Vec<u8> {
        let w: Vec<f32> = self.params.iter().map(|&x| x as f32).collect();
        ncds_embedded::blob::encode(self.net.header.clone(), &w).expect("header encodes")
    }
}

/// Writes `bytes` to `path` atomically (temp file in the same folder, then rename).
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    use anyhow::Context;
    use std::io::Write;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    let name = path
        .file_name()
        .context("output path has no file name")?
        .to_string_lossy();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let mut f =
        std::fs::File::create(&tmp).with_context(|| format!("{}: cannot create", tmp.display()))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .with_context(|| format!("{}: write failed", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("{}: cannot rename into place", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod pair_tests {
    use super::*;
    use crate::data::Demo;

    #[test]
    fn central_differences_are_exact_on_quadratics_and_the_target_is_at_rest() {
        let t: Vec<f64> = (0..6)
            .map(|i| 0.1 * i as f64 + 0.01 * (i * i) as f64)
            .collect();
        let x: Vec<Vec<f64>> = t.iter().map(|&s| vec![3.0 * s * s - s, 2.0 * s]).collect();
        let ds = Dataset {
            source: "q".into(),
            unit: "mm".into(),
            demos: vec![Demo { t: t.clone(), x }],
        };
        let (_, v) = training_pairs(&ds, 1.0, &[0.0, 0.0], Loss::Velocity);
        for i in 1..5 {
            // Central difference of a quadratic on a non-uniform grid is exact
            // at the interval's midpoint time.
            let mid = 0.5 * (t[i - 1] + t[i + 1]);
            assert!((v[[i, 0]] - (6.0 * mid - 1.0)).abs() < 1e-12);
            assert!((v[[i, 1]] - 2.0).abs() < 1e-12);
        }
        assert_eq!((v[[5, 0]], v[[5, 1]]), (0.0, 0.0));
        let (_, s) = training_pairs(&ds, 1.0, &[0.0, 0.0], Loss::Step);
        assert!((s[[0, 1]] - 2.0).abs() < 1e-12 && (s[[0, 0]] - (3.0 * t[1] - 1.0)).abs() < 1e-12);
    }
}
