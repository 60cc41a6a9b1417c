//! The restart search: several initializations warm up on the same
//! schedule, the best-ranked one continues.

use super::candidate::{candidate_rng, Candidate};
use super::config::TrainConfig;
use super::objective::{Objective, TrainingSet};
use indicatif::ProgressBar;

/// Warm-up epochs of each candidate: `cfg.restart_epochs` (at most the
/// whole schedule) with a search, none without one.
pub fn warm_up_epochs(cfg: &TrainConfig) -> usize {
    if cfg.restarts > 1 {
        cfg.restart_epochs.min(cfg.epochs)
    } else {
        0
    }
}

/// Trains `cfg.restarts` candidates [`warm_up_epochs`] epochs each, on the
/// generator streams `first_stream ..`, and returns the best-ranked one
/// (the first on ties; the first candidate alone without a search), ready
/// to continue.
pub fn search(
    ts: &TrainingSet,
    ob: &Objective,
    bar: &ProgressBar,
    first_stream: usize,
) -> Candidate {
    let restarts = ob.cfg.restarts.max(1);
    let warm = warm_up_epochs(ob.cfg);
    (first_stream..first_stream + restarts)
        .map(|k| {
            let mut c = Candidate::new(&ts.net, ts.x.nrows(), candidate_rng(ob.cfg.seed, k));
            for _ in 0..warm {
                c.epoch(ob);
                bar.set_message(format!(
                    "{:.3e} (candidate {})",
                    c.last_loss,
                    k - first_stream + 1
                ));
                bar.inc(1);
            }
            let score = if restarts > 1 { c.rank(ob) } else { 0.0 };
            (score, c)
        })
        .reduce(|a, b| if b.0 < a.0 { b } else { a })
        .expect("at least one candidate")
        .1
}
