//! The benchmark suite: every motion × kind × seed trained at the defaults
//! and evaluated, one JSON per job (a finished job is never redone, so an
//! interrupted suite resumes), and one summary table.

use crate::data::{self, LASA_SHAPES};
use crate::eval::{self, median};
use crate::spec::ModelSpec;
use crate::train::{self, TrainConfig};
use crate::{bench, deployed, seds};
use anyhow::{bail, Context, Result};
use ncds_embedded::blob::ModelKind;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// What a suite job trains: one of the model kinds at its defaults, or a
/// named configuration of one (the `kind` column of the summary).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// The default kind.
    Metric,
    /// The paper's model.
    Ncds,
    /// The field pinned to the target.
    Anchored,
    /// Euclideanizing flows (Rana et al. 2020): the default kind with a
    /// linear field, `ẋ = −J_ψ⁻¹ K (ψ(x) − ψ(x*))`, `K = LᵀL + εI` learned
    /// (`train --field linear`; the paper fixes `K = I`).
    Eflow,
    /// SEDS (Khansari-Zadeh & Billard 2011): Gaussian mixture regression
    /// with stable linear components (`train --kind seds`).
    Seds,
    /// The default kind's latent option, `train --latent d` with d = 2
    /// (`SUITE_LATENT_DIM`; D − 1 for smaller D) and the default decay.
    Latent,
    /// The default kind at its structure above 2-D (H = 64, Q = 8, 8
    /// affine couplings × 32; on 2-D data `train --hidden 64 --quadrature 8
    /// --flow-hidden 32 --coupling affine`).
    Affine,
    /// `affine` with spline couplings of 8 bins (`train --coupling spline`
    /// above 2-D).
    Spline,
    /// The latent option with `spline`'s couplings, the paper's decoder.
    LatentSpline,
    /// The latent option with `affine`'s couplings (above 2-D `train
    /// --latent 2 --coupling affine`).
    LatentAffine,
    /// The default kind sized for a 1 kHz loop on a Cortex-M4F (`train
    /// --preset m4f-1khz`).
    #[value(name = "m4f-1khz")]
    M4f1khz,
}

/// The latent dimension of the suite's `latent` method: the paper's 2.
pub const SUITE_LATENT_DIM: usize = 2;

impl Method {
    /// Every method, in `--kinds` order.
    pub const ALL: [Method; 11] = [
        Method::Metric,
        Method::Ncds,
        Method::Anchored,
        Method::Eflow,
        Method::Seds,
        Method::Latent,
        Method::Affine,
        Method::Spline,
        Method::LatentSpline,
        Method::LatentAffine,
        Method::M4f1khz,
    ];

    /// Its name in `--kinds`, job names and the summary.
    pub fn name(self) -> &'static str {
        match self {
            Method::Eflow => "eflow",
            Method::Latent => "latent",
            Method::Affine => "affine",
            Method::Spline => "spline",
            Method::LatentSpline => "latent-spline",
            Method::LatentAffine => "latent-affine",
            Method::M4f1khz => "m4f-1khz",
            k => k.kind().name(),
        }
    }

    /// The model kind it trains.
    pub fn kind(self) -> ModelKind {
        match self {
            Method::Metric
            | Method::Eflow
            | Method::Latent
            | Method::Affine
            | Method::Spline
            | Method::LatentSpline
            | Method::LatentAffine
            | Method::M4f1khz => ModelKind::Metric,
            Method::Ncds => ModelKind::Ncds,
            Method::Anchored => ModelKind::Anchored,
            Method::Seds => ModelKind::Seds,
        }
    }

    /// Its model structure in dimension `dim` (`pose`: pose
    /// demonstrations), the one `train` gives its flags there.
    pub fn spec(self, dim: usize, pose: bool) -> ModelSpec {
        if self == Method::Seds {
            return seds::spec(dim, &seds::SedsConfig::default());
        }
        let mut spec = match self {
            Method::Affine | Method::Spline | Method::LatentSpline | Method::LatentAffine => {
                ModelSpec::defaults_above_2d(self.kind(), dim)
            }
            Method::Latent => ModelSpec::latent_defaults(self.kind(), dim, pose),
            _ => ModelSpec::defaults(self.kind(), dim),
        };
        if self == Method::Eflow {
            spec.field = ncds_embedded::blob::FieldKind::Linear;
        }
        if self == Method::M4f1khz {
            return spec.m4f_1khz(pose);
        }
        if matches!(self, Method::Spline | Method::LatentSpline) {
            spec.coupling = crate::spec::DEFAULT_SPLINE;
        }
        if matches!(
            self,
            Method::Latent | Method::LatentSpline | Method::LatentAffine
        ) {
            spec.latent = Some(ncds_embedded::blob::LatentSpec {
                dim: SUITE_LATENT_DIM.min(dim - 1) as u16,
                decay: crate::spec::DEFAULT_LATENT_DECAY,
            });
        }
        spec
    }
}

/// One job: a motion, a method and a seed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Job {
    /// The motion: a canonical LASA name, or `csv:PATH`.
    pub motion: String,
    /// What it trains.
    pub kind: Method,
    /// Training seed.
    pub seed: u64,
}

impl Job {
    /// The job's file stem, `MOTION-KIND-sSEED` ([`motion_label`]).
    pub fn name(&self) -> String {
        format!(
            "{}-{}-s{}",
            motion_label(&self.motion),
            self.kind.name(),
            self.seed
        )
    }
}

/// The prefix of a motion read from a user's CSV file: `csv:PATH`.
pub const CSV_PREFIX: &str = "csv:";

/// The CSV file of a `csv:PATH` motion.
pub fn csv_path(motion: &str) -> Option<&Path> {
    motion.strip_prefix(CSV_PREFIX).map(Path::new)
}

/// A motion's name in job names and the summary: the LASA name (`A+B`
/// when stacked), or a CSV file's stem.
pub fn motion_label(motion: &str) -> String {
    match csv_path(motion) {
        Some(p) => p
            .file_stem()
            .map_or_else(|| "csv".into(), |s| s.to_string_lossy().into_owned()),
        None => motion.to_string(),
    }
}

/// The motions of users' demonstration files (a comma list of
/// `demo,t,x1..xD` CSV paths), as `csv:ABSOLUTE_PATH`, each with the
/// demonstrations read from it: each file is read and checked now, before
/// anything trains, and two files may not share a stem (it names their
/// jobs).
pub fn csv_motions(files: &str) -> Result<Vec<(String, data::Dataset)>> {
    let mut out: Vec<(String, data::Dataset)> = Vec::new();
    for f in files.split(',').map(str::trim).filter(|f| !f.is_empty()) {
        let ds = data::load_csv(Path::new(f)).with_context(|| format!("--csv {f}"))?;
        data::check_trainable(&ds).context("--csv")?;
        let abs = std::fs::canonicalize(f).with_context(|| format!("--csv {f}"))?;
        let motion = format!("{CSV_PREFIX}{}", abs.display());
        let label = motion_label(&motion);
        if out.iter().any(|(m, _)| motion_label(m) == label) {
            bail!("--csv: two files are named `{label}`; rename one (the stem names its jobs)");
        }
        out.push((motion, ds));
    }
    if out.is_empty() {
        bail!("--csv: no file given");
    }
    Ok(out)
}

/// What a job measured; the JSON of one job and one row of the summary.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct JobResult {
    /// The motion's label ([`motion_label`]).
    pub motion: String,
    /// Model kind.
    pub kind: String,
    /// Training seed.
    pub seed: u64,
    /// DTWD (the paper's sum), mean over demos (the motion's unit: mm for LASA).
    pub dtwd_mean: f64,
    /// Per-point DTWD, mean over demos (the motion's unit: mm for LASA).
    pub dtwd_point_mean: f64,
    /// RMSE at matched time, mean over demos (the motion's unit: mm for LASA).
    pub rmse: f64,
    /// Discrete Fréchet distance, mean over demos (the motion's unit: mm for LASA).
    pub frechet: f64,
    /// Largest distance to the target after 3 durations (the motion's unit: mm for LASA).
    pub dist_3t_max: f64,
    /// Share of `eval`'s starts that reach the target.
    pub reach_frac: f64,
    /// Share of the 48 out-of-distribution starts that reach it.
    pub ood_reach_frac: f64,
    /// Worst excursion of those rollouts outside the margin box (the motion's unit: mm for LASA).
    pub ood_excursion_max: f64,
    /// Wall time of training (s).
    pub train_s: f64,
    /// Median time of one deployed `f(x)` (µs).
    pub f_us: f64,
}

/// The suite's columns, in order: the contract of `summary.csv`.
pub const COLUMNS: [&str; 13] = [
    "motion",
    "kind",
    "seed",
    "dtwd_mean",
    "rmse",
    "frechet",
    "dist_3t_max",
    "reach_frac",
    "ood_reach_frac",
    "train_s",
    "dtwd_point_mean",
    "ood_excursion_max",
    "f_us",
];

/// The motions `names` names (`all`: the 30 LASA motions), canonical and
/// checked, before any training starts.
pub fn motions(names: &str) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for entry in names.split(',').map(str::trim) {
        if entry.eq_ignore_ascii_case("all") {
            out.extend(LASA_SHAPES.iter().map(|s| s.to_string()));
            continue;
        }
        let parts: Vec<String> = entry
            .split('+')
            .map(|name| {
                let name = name.trim();
                LASA_SHAPES
                    .iter()
                    .find(|s| s.eq_ignore_ascii_case(name))
                    .map(|s| s.to_string())
                    .with_context(|| {
                        format!(
                            "--lasa: unknown motion `{name}`; known: all, {} (stack shapes with +, e.g. Angle+Sine)",
                            LASA_SHAPES.join(", ")
                        )
                    })
            })
            .collect::<Result<_>>()?;
        let max = ncds_embedded::field::MAX_DIM;
        if 2 * parts.len() > max {
            bail!(
                "--lasa: `{entry}` stacks {} shapes, {} coordinates; a model takes at most {max} ({} shapes)",
                parts.len(),
                2 * parts.len(),
                max / 2
            );
        }
        out.push(parts.join("+"));
    }
    if out.is_empty() || out.iter().any(String::is_empty) {
        bail!("--lasa: no motion given");
    }
    Ok(out)
}

/// The demonstrations of a suite motion: one LASA shape, shapes stacked
/// along the coordinates (`Angle+Sine` is 4-D), or a `csv:PATH` file.
pub fn load_motion(lasa_dir: &Path, motion: &str) -> Result<data::Dataset> {
    match csv_path(motion) {
        Some(p) => data::load_csv(p),
        None => data::load_lasa(lasa_dir, &motion.replace('+', ",")),
    }
}

/// A suite's plan: its settings and every job, `DIR/manifest.json`. Jobs
/// are independent: any process that reads the manifest can run any of
/// them ([`run_job`]) into the same folder, or into another whose
/// `jobs/*.json` are copied back before the merge ([`merge`]).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    /// Epochs for every job (`None`: each kind's default).
    pub epochs: Option<usize>,
    /// The fit check's reference test for every network job (`None`: each
    /// kind's default; `Some(0)`: off), `train --fit-reference`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit_reference: Option<f64>,
    /// Seconds over which every job smooths its demos before training
    /// (`None`: not smoothed), `train --smooth`; jobs are evaluated on the
    /// demos as recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub smooth: Option<f64>,
    /// The jobs, in summary order.
    pub jobs: Vec<PlannedJob>,
}

/// One manifest entry.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct PlannedJob {
    /// File stem of its JSON and blob, `MOTION-KIND-sSEED`.
    pub name: String,
    /// The motion: a LASA name, or `csv:PATH` ([`csv_motions`]).
    pub motion: String,
    /// Kind name.
    pub kind: String,
    /// Seed.
    pub seed: u64,
}

impl Manifest {
    /// The plan of `jobs` at `epochs`.
    pub fn new(jobs: &[Job], epochs: Option<usize>) -> Self {
        Self {
            epochs,
            fit_reference: None,
            smooth: None,
            jobs: jobs
                .iter()
                .map(|j| PlannedJob {
                    name: j.name(),
                    motion: j.motion.clone(),
                    kind: j.kind.name().to_string(),
                    seed: j.seed,
                })
                .collect(),
        }
    }

    /// The manifest's file in a suite folder.
    pub fn path(dir: &Path) -> std::path::PathBuf {
        dir.join("manifest.json")
    }

    /// Reads `DIR/manifest.json`, naming the file in every error.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = Self::path(dir);
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "cannot read {} (plan the suite first: `ncds-train suite --lasa … -o {} --plan`)",
                path.display(),
                dir.display()
            )
        })?;
        let m: Self = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a suite manifest", path.display()))?;
        for j in &m.jobs {
            j.job()
                .with_context(|| format!("{}: job `{}`", path.display(), j.name))?;
        }
        Ok(m)
    }

    /// Writes `DIR/manifest.json` and `DIR/jobs.txt` (one job name per
    /// line, for schedulers); an existing plan must be the same one.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let path = Self::path(dir);
        if path.exists() {
            let old = Self::read(dir)?;
            if &old != self {
                bail!(
                    "{} holds another suite's plan (other motions, kinds, seeds, epochs, fit reference or smoothing); use another -o folder",
                    path.display()
                );
            }
            return Ok(());
        }
        create_folder(dir)?;
        let names: String = self.jobs.iter().map(|j| format!("{}\n", j.name)).collect();
        ncds_output::write_atomic(&dir.join("jobs.txt"), names.as_bytes())?;
        let text = serde_json::to_string_pretty(self).context("manifest")?;
        Ok(ncds_output::write_atomic(&path, text.as_bytes())?)
    }

    /// The job called `name`, or the `index`-th (1-based, as Slurm array
    /// task ids count), as an error naming the manifest if there is none.
    pub fn find(&self, name: Option<&str>, index: Option<usize>) -> Result<&PlannedJob> {
        let found = match (name, index) {
            (Some(n), _) => self.jobs.iter().find(|j| j.name == n),
            (None, Some(i)) => i.checked_sub(1).and_then(|i| self.jobs.get(i)),
            (None, None) => None,
        };
        found.with_context(|| match (name, index) {
            (Some(n), _) => format!(
                "no job `{n}` in the manifest ({} jobs; see jobs.txt)",
                self.jobs.len()
            ),
            _ => format!(
                "job index {} is not in 1..={}",
                index.unwrap_or(0),
                self.jobs.len()
            ),
        })
    }
}

impl PlannedJob {
    /// The job it names.
    pub fn job(&self) -> Result<Job> {
        let kind = Method::ALL
            .into_iter()
            .find(|k| k.name() == self.kind)
            .with_context(|| format!("unknown kind `{}`", self.kind))?;
        let motion = if csv_path(&self.motion).is_some() {
            self.motion.clone()
        } else {
            motions(&self.motion)?.remove(0)
        };
        let job = Job {
            motion,
            kind,
            seed: self.seed,
        };
        if job.name() != self.name {
            bail!(
                "name `{}` does not match its job `{}`",
                self.name,
                job.name()
            );
        }
        Ok(job)
    }
}

/// Every job's result from `DIR/jobs/*.json`, in manifest order, or an
/// error listing the jobs without one.
pub fn merge(dir: &Path, m: &Manifest) -> Result<Vec<JobResult>> {
    let mut results = Vec::with_capacity(m.jobs.len());
    let mut missing = Vec::new();
    for j in &m.jobs {
        match finished(&dir.join("jobs").join(format!("{}.json", j.name))) {
            Some(r) => results.push(r),
            None => missing.push(j.name.as_str()),
        }
    }
    if !missing.is_empty() {
        bail!(
            "{} of {} jobs have no result in {}: {}",
            missing.len(),
            m.jobs.len(),
            dir.join("jobs").display(),
            missing.join(", ")
        );
    }
    Ok(results)
}

/// Every motion × kind × seed, in that order.
pub fn jobs(motions: &[String], kinds: &[Method], seeds: u64) -> Vec<Job> {
    let mut out = Vec::new();
    for m in motions {
        for &kind in kinds {
            for seed in 0..seeds {
                out.push(Job {
                    motion: m.clone(),
                    kind,
                    seed,
                });
            }
        }
    }
    out
}

/// Trains and evaluates one job at the kind's defaults and the plan's
/// settings (its epoch count, the network kinds' reference test, the
/// smoothing of the training demos), writing its blob to `model`. The
/// paper's `ncds` trains as the paper does, without the fit check's
/// retries. The job is evaluated on the demos as recorded.
pub fn run_job(job: &Job, lasa_dir: &Path, plan: &Manifest, model: &Path) -> Result<JobResult> {
    let (epochs, fit_reference) = (plan.epochs, plan.fit_reference);
    let raw = load_motion(lasa_dir, &job.motion)?;
    data::check_trainable(&raw)?;
    let smoothed = plan.smooth.map(|sigma| crate::smooth::smooth(&raw, sigma));
    let train_ds = data::preprocess(smoothed.as_ref().unwrap_or(&raw), train::DEFAULT_DOWNSAMPLE);
    let t0 = Instant::now();
    let blob = match job.kind {
        Method::Seds => seds::train(
            &train_ds,
            &seds::SedsConfig {
                seed: job.seed,
                iterations: epochs.unwrap_or(seds::DEFAULT_ITERATIONS),
                ..Default::default()
            },
        )
        .to_blob(),
        _ => train_network(job, &train_ds, epochs, fit_reference),
    };
    let train_s = t0.elapsed().as_secs_f64();
    ncds_output::write_atomic(model, &blob)?;
    let m = deployed::load_bytes(&blob, &job.name())?;
    let eval_ds = data::preprocess(&raw, 1);
    let r = eval::evaluate(&m, &eval_ds);
    let (f_ns, _) = bench::velocity_ns(&m, 2_000);
    Ok(JobResult {
        motion: motion_label(&job.motion),
        kind: job.kind.name().to_string(),
        seed: job.seed,
        dtwd_mean: r.dtwd_mean,
        dtwd_point_mean: r.dtwd_point_mean,
        rmse: r.rmse_mean,
        frechet: r.frechet_mean,
        dist_3t_max: r.dist_after_3t_max,
        reach_frac: r.reach_frac,
        ood_reach_frac: r.ood.reach_frac,
        ood_excursion_max: r.ood.excursion_max,
        train_s,
        f_us: f_ns / 1000.0,
    })
}

/// The blob of a network kind's job trained at its defaults.
fn train_network(
    job: &Job,
    train_ds: &data::Dataset,
    epochs: Option<usize>,
    fit_reference: Option<f64>,
) -> Vec<u8> {
    let spec = job.kind.spec(train_ds.dim(), train_ds.pose.is_some());
    let cfg = TrainConfig {
        seed: job.seed,
        progress: false,
        epochs: epochs.unwrap_or(train::default_epochs(job.kind.kind(), train_ds.dim())),
        // The baseline trains as its paper does: no fit check.
        fit_retries: if job.kind == Method::Ncds {
            0
        } else {
            train::DEFAULT_FIT_RETRIES
        },
        // Without retries (`ncds`) the reference test is off as well.
        fit_reference,
        // The baselines deploy their field as their papers do: no limit.
        speed_limit: if matches!(job.kind, Method::Ncds | Method::Eflow) {
            train::SpeedLimit::Off
        } else {
            train::DEFAULT_SPEED_LIMIT
        },
        ..TrainConfig::for_kind(job.kind.kind(), train_ds.dim())
    };
    train::train(&spec, train_ds, &cfg).to_blob()
}

/// The figure of every 2-D motion for one kind and seed: `grid-KIND-sSEED.png`
/// in `dir`, drawn from the job models in `models` (streamlines, demos and
/// rollouts per motion, six columns), like the paper's LASA figure.
/// Returns the file written.
pub fn write_grid(
    dir: &Path,
    models: &Path,
    motions: &[String],
    kind: Method,
    seed: u64,
    lasa_dir: &Path,
) -> Result<std::path::PathBuf> {
    let mut loaded = Vec::with_capacity(motions.len());
    for motion in motions {
        let job = Job {
            motion: motion.clone(),
            kind,
            seed,
        };
        let ds = data::preprocess(&load_motion(lasa_dir, motion)?, 1);
        if ds.dim() != 2 {
            continue;
        }
        let model = deployed::load(&models.join(format!("{}.ncds", job.name())))?;
        loaded.push((model, ds, motion_label(motion)));
    }
    if loaded.is_empty() {
        bail!("the suite has no 2-D motion to draw");
    }
    let panels: Vec<crate::plot::Panel> = loaded
        .iter()
        .map(|(model, data, motion)| crate::plot::Panel {
            model,
            data,
            title: motion.to_string(),
        })
        .collect();
    let out = dir.join(format!("grid-{}-s{seed}.png", kind.name()));
    crate::plot::plot_grid(&panels, 6.min(panels.len()), &out)?;
    Ok(out)
}

fn row(r: &JobResult) -> Vec<String> {
    vec![
        r.motion.clone(),
        r.kind.clone(),
        r.seed.to_string(),
        format!("{}", r.dtwd_mean),
        format!("{}", r.rmse),
        format!("{}", r.frechet),
        format!("{}", r.dist_3t_max),
        format!("{}", r.reach_frac),
        format!("{}", r.ood_reach_frac),
        format!("{:.3}", r.train_s),
        format!("{}", r.dtwd_point_mean),
        format!("{}", r.ood_excursion_max),
        format!("{:.3}", r.f_us),
    ]
}

/// `summary.csv`: one row per job, [`COLUMNS`] as its header.
pub fn summary_csv(results: &[JobResult]) -> String {
    let mut s = COLUMNS.join(",");
    s.push('\n');
    for r in results {
        s.push_str(&row(r).join(","));
        s.push('\n');
    }
    s
}

/// The unit of a motion's lengths: `mm` for a LASA motion, empty for a
/// CSV's coordinates, which carry no unit.
pub fn motion_unit(motion: &str) -> &'static str {
    if csv_path(motion).is_some() {
        ""
    } else {
        "mm"
    }
}

/// The unit of the lengths in a summary of `motions`: theirs if they share
/// one, else "data units".
pub fn summary_unit<'a>(motions: impl IntoIterator<Item = &'a str>) -> &'static str {
    let mut units = motions.into_iter().map(motion_unit);
    match units.next() {
        Some(first) if !first.is_empty() && units.all(|u| u == first) => first,
        _ => "data units",
    }
}

/// `summary.md`: every job, then per kind the mean, median and worst of
/// each metric over its jobs; lengths in `unit` ([`summary_unit`]).
pub fn summary_md(results: &[JobResult], unit: &str) -> String {
    let mut s = String::from("# Suite summary\n\n");
    let _ = writeln!(
        s,
        "| motion | kind | seed | DTWD per point ({unit}) | RMSE ({unit}) | Fréchet ({unit}) | 3T ({unit}) | reach | OOD reach | OOD excursion ({unit}) | train (s) | f(x) (µs) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in results {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.4} | {:.0} % | {:.0} % | {:.1} | {:.1} | {:.1} |",
            r.motion,
            r.kind,
            r.seed,
            r.dtwd_point_mean,
            r.rmse,
            r.frechet,
            r.dist_3t_max,
            100.0 * r.reach_frac,
            100.0 * r.ood_reach_frac,
            r.ood_excursion_max,
            r.train_s,
            r.f_us
        );
    }
    let mut kinds: Vec<&str> = results.iter().map(|r| r.kind.as_str()).collect();
    kinds.sort();
    kinds.dedup();
    let _ = writeln!(
        s,
        "\n| kind | jobs | statistic | DTWD per point | RMSE | Fréchet | 3T | reach | OOD reach |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for k in kinds {
        let rs: Vec<&JobResult> = results.iter().filter(|r| r.kind == k).collect();
        let col = |f: fn(&JobResult) -> f64| rs.iter().map(|r| f(r)).collect::<Vec<f64>>();
        let cols = [
            col(|r| r.dtwd_point_mean),
            col(|r| r.rmse),
            col(|r| r.frechet),
            col(|r| r.dist_3t_max),
            col(|r| r.reach_frac),
            col(|r| r.ood_reach_frac),
        ];
        let n = rs.len();
        for (stat, f) in [
            (
                "mean",
                (|v: &Vec<f64>| v.iter().sum::<f64>() / v.len() as f64) as fn(&Vec<f64>) -> f64,
            ),
            ("median", |v: &Vec<f64>| median(v.clone())),
            ("worst", |v: &Vec<f64>| {
                v.iter()
                    .copied()
                    .fold(f64::NEG_INFINITY, crate::eval::max_or_nan)
            }),
        ] {
            let mut vals: Vec<String> = cols.iter().map(|c| format!("{:.3}", f(c))).collect();
            if stat == "worst" {
                // The worst reach is the smallest share.
                for (i, c) in cols.iter().enumerate().skip(4) {
                    vals[i] = format!(
                        "{:.3}",
                        c.iter()
                            .copied()
                            .fold(f64::INFINITY, crate::eval::min_or_nan)
                    );
                }
            }
            let _ = writeln!(s, "| {k} | {n} | {stat} | {} |", vals.join(" | "));
        }
    }
    s
}

/// Reads a finished job's JSON, if there is one that parses.
pub fn finished(path: &Path) -> Option<JobResult> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text).ok()
}

/// Writes one job's JSON.
pub fn write_job(path: &Path, r: &JobResult) -> Result<()> {
    let text = serde_json::to_string_pretty(r).context("job result")?;
    Ok(ncds_output::write_atomic(path, text.as_bytes())?)
}

/// Creates `dir` and its parents (nothing if it exists); an error names it.
pub fn create_folder(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create the folder", dir.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motion_names_are_checked_and_all_is_the_thirty() {
        assert_eq!(motions("all").unwrap().len(), 30);
        assert_eq!(motions("sshape, Worm").unwrap(), ["Sshape", "Worm"]);
        assert_eq!(
            motions("all,angle+SINE").unwrap().last().unwrap(),
            "Angle+Sine"
        );
        assert!(motions("Angle+Nope").is_err() && motions("Angle+").is_err());
        let e = motions("Sshape,Nope").unwrap_err().to_string();
        assert!(e.contains("`Nope`") && e.contains("Multi_Models_1"), "{e}");
        let j = jobs(
            &motions("Angle,Worm").unwrap(),
            &[Method::Metric, Method::Ncds],
            2,
        );
        assert_eq!(j.len(), 8);
        assert_eq!(j[3].name(), "Angle-ncds-s1");
        // Euclideanizing flows: the default kind with a linear field, its
        // own name in jobs and plans.
        let e = jobs(&motions("Worm").unwrap(), &[Method::Eflow], 1);
        assert_eq!(e[0].name(), "Worm-eflow-s0");
        let spec = Method::Eflow.spec(2, false);
        assert_eq!(spec.kind, ModelKind::Metric);
        assert_eq!(spec.field, ncds_embedded::blob::FieldKind::Linear);
        assert_eq!(
            Method::Metric.spec(2, false).field,
            ncds_embedded::blob::FieldKind::Network
        );
        let m = Manifest::new(&e, None);
        assert_eq!(m.jobs[0].job().unwrap(), e[0]);
        // The latent option: d = 2, or D − 1 below 3-D; a plan names it.
        let l = jobs(&motions("Angle+Sine").unwrap(), &[Method::Latent], 1);
        assert_eq!(l[0].name(), "Angle+Sine-latent-s0");
        let latent = |d| Method::Latent.spec(d, false).latent.map(|l| l.dim);
        assert_eq!(
            (latent(2), latent(4), latent(8)),
            (Some(1), Some(2), Some(2))
        );
        assert_eq!(Method::Metric.spec(4, false).latent, None);
        let m = Manifest::new(&l, None);
        assert_eq!(m.jobs[0].job().unwrap(), l[0]);
        // Spline couplings, direct and latent: their own names, the
        // default kind's structure otherwise.
        let sp = jobs(
            &motions("Angle+Sine").unwrap(),
            &[Method::Spline, Method::LatentSpline],
            1,
        );
        assert_eq!(sp[0].name(), "Angle+Sine-spline-s0");
        assert_eq!(sp[1].name(), "Angle+Sine-latent-spline-s0");
        let m = Manifest::new(&sp, None);
        assert_eq!(m.jobs[1].job().unwrap(), sp[1]);
        let spline = crate::spec::DEFAULT_SPLINE;
        assert_eq!(Method::Spline.spec(4, false).coupling, spline);
        assert_eq!(Method::Spline.spec(4, false).latent, None);
        assert_eq!(Method::LatentSpline.spec(4, false).coupling, spline);
        assert_eq!(
            Method::LatentSpline.spec(4, false).latent.map(|l| l.dim),
            Some(2)
        );
        let affine4 = Method::LatentAffine.spec(4, false);
        assert_eq!(affine4.coupling, ncds_embedded::blob::Coupling::Affine);
        assert_eq!(affine4.latent.map(|l| l.dim), Some(2));
        // `latent` is `train --latent`'s default: splines from 3-D to 7-D,
        // affine couplings above.
        assert_eq!(Method::Latent.spec(4, false).coupling, spline);
        assert_eq!(Method::Latent.spec(7, false).coupling, spline);
        assert_eq!(
            Method::Latent.spec(8, false).coupling,
            ncds_embedded::blob::Coupling::Affine
        );
        assert_eq!(
            Method::Latent.spec(2, false).coupling,
            Method::Metric.spec(2, false).coupling
        );
        // The M4F preset: its structure, splines in 2-D.
        let m = jobs(&motions("Worm").unwrap(), &[Method::M4f1khz], 1);
        assert_eq!(m[0].name(), "Worm-m4f-1khz-s0");
        let p = Method::M4f1khz.spec(2, false);
        assert_eq!(
            (p.hidden, p.quadrature, p.flow_layers, p.flow_hidden),
            crate::spec::M4F_1KHZ
        );
        assert_eq!(p.coupling, crate::spec::m4f_1khz_coupling(2));
        assert_ne!(p.coupling, ncds_embedded::blob::Coupling::Affine);
        // In 2-D the default is the preset's structure; `affine` and
        // `spline` keep the structure above 2-D, where `affine` is the
        // default.
        let structure = |s: ModelSpec| {
            (
                s.hidden,
                s.quadrature,
                s.flow_layers,
                s.flow_hidden,
                s.coupling,
            )
        };
        assert_eq!(structure(Method::Metric.spec(2, false)), structure(p));
        let above = |coupling| (64, 8, 8, 32, coupling);
        let affine = ncds_embedded::blob::Coupling::Affine;
        for d in [2, 7] {
            assert_eq!(
                structure(Method::Affine.spec(d, false)),
                above(affine),
                "{d}-D"
            );
            assert_eq!(
                structure(Method::Spline.spec(d, false)),
                above(spline),
                "{d}-D"
            );
        }
        assert_eq!(structure(Method::Metric.spec(7, false)), above(affine));
        assert_eq!(
            structure(Method::Eflow.spec(2, false)),
            structure(Method::Metric.spec(2, false))
        );
        // Pose demonstrations (6-D states) take the structure `train` gives
        // them: the preset's pose couplings, affine latent models.
        let pose = Method::M4f1khz.spec(6, true);
        assert_eq!(
            structure(pose),
            (32, 4, crate::spec::M4F_1KHZ_POSE_FLOW_LAYERS, 16, affine)
        );
        assert_ne!(
            crate::spec::M4F_1KHZ_POSE_FLOW_LAYERS,
            Method::M4f1khz.spec(6, false).flow_layers
        );
        assert_eq!(Method::Latent.spec(6, true).coupling, affine);
        assert_eq!(Method::Latent.spec(6, false).coupling, spline);
    }

    #[test]
    fn the_summary_has_the_contract_columns_and_per_kind_statistics() {
        let r = |motion: &str, kind: &str, d: f64, reach: f64| JobResult {
            motion: motion.into(),
            kind: kind.into(),
            seed: 0,
            dtwd_mean: 1000.0 * d,
            dtwd_point_mean: d,
            rmse: 2.0 * d,
            frechet: 3.0 * d,
            dist_3t_max: 0.0,
            reach_frac: reach,
            ood_reach_frac: reach,
            ood_excursion_max: 1.0,
            train_s: 1.0,
            f_us: 5.0,
        };
        let rs = [
            r("A", "metric", 1.0, 1.0),
            r("B", "metric", 3.0, 0.5),
            r("A", "ncds", 2.0, 0.0),
        ];
        let csv = summary_csv(&rs);
        let header = csv.lines().next().unwrap();
        assert!(header.starts_with(
            "motion,kind,seed,dtwd_mean,rmse,frechet,dist_3t_max,reach_frac,ood_reach_frac,train_s"
        ));
        assert_eq!(csv.lines().count(), 4);
        let md = summary_md(&rs, "mm");
        assert!(md.contains("| DTWD per point (mm) |"), "{md}");
        assert_eq!(summary_unit(["Sshape", "Angle"]), "mm");
        assert_eq!(summary_unit(["Sshape", "csv:/d/joints.csv"]), "data units");
        assert_eq!(summary_unit(["csv:/d/joints.csv"]), "data units");
        assert!(
            md.contains("| metric | 2 | mean | 2.000 | 4.000 | 6.000 | 0.000 | 0.750 | 0.750 |"),
            "{md}"
        );
        assert!(
            md.contains("| metric | 2 | worst | 3.000 | 6.000 | 9.000 | 0.000 | 0.500 | 0.500 |"),
            "{md}"
        );
        assert!(md.contains("| ncds | 1 | median | 2.000 |"), "{md}");
    }

    #[test]
    fn a_plan_records_the_reference_test_and_smoothing_and_reads_plans_without_them() {
        let j = jobs(&motions("Worm").unwrap(), &[Method::Metric], 1);
        let plain = Manifest::new(&j, None);
        let text = serde_json::to_string(&plain).unwrap();
        assert!(!text.contains("fit_reference"), "{text}");
        assert!(!text.contains("smooth"), "{text}");
        let set = Manifest {
            fit_reference: Some(0.0),
            smooth: Some(0.02),
            ..plain.clone()
        };
        let text = serde_json::to_string(&set).unwrap();
        let back: Manifest = serde_json::from_str(&text).unwrap();
        assert_eq!((back.fit_reference, back.smooth), (Some(0.0), Some(0.02)));
        assert_ne!(back, plain, "another setting, another plan");
        let old = r#"{"epochs":null,"jobs":[{"name":"Worm-metric-s0","motion":"Worm","kind":"metric","seed":0}]}"#;
        let read: Manifest = serde_json::from_str(old).unwrap();
        assert_eq!(read, plain);
    }
}
