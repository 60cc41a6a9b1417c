//! One optimization run: parameters, optimizer state, shuffling generator
//! and the best parameters seen. The candidates of a restart search are
//! runs that differ only in their generator.

use super::config::RestartScore;
use super::objective::Objective;
use super::optimizer::{clip_factor, cosine_lr, Adam};
use crate::net::Net;
use rand::seq::SliceRandom;
use rand::SeedableRng;

/// An optimization run of the training loop.
pub struct Candidate {
    /// Current parameters.
    pub p: Vec<f64>,
    adam: Adam,
    rng: rand_chacha::ChaCha8Rng,
    order: Vec<usize>,
    best: (f64, Vec<f64>),
    /// The last epoch's loss.
    pub last_loss: f64,
}

/// The generator of restart candidate `k`: candidate 0 is the seed's own
/// stream, so one candidate trains exactly as without a search.
pub fn candidate_rng(seed: u64, k: usize) -> rand_chacha::ChaCha8Rng {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    if k > 0 {
        rng.set_stream(k as u64);
    }
    rng
}

fn add_into(a: &mut [f64], b: &[f64]) {
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
}

impl Candidate {
    /// A run on `n` rows from `net`'s initialization drawn from `rng`.
    pub fn new(net: &Net, n: usize, mut rng: rand_chacha::ChaCha8Rng) -> Self {
        let p = net.init(&mut rng);
        Self {
            adam: Adam::new(p.len()),
            best: (f64::INFINITY, p.clone()),
            p,
            rng,
            order: (0..n).collect(),
            last_loss: f64::INFINITY,
        }
    }

    /// One pass over the data in a fresh random order; each minibatch's
    /// gradient is computed in two halves on the two cores.
    pub fn epoch(&mut self, ob: &Objective) {
        let cfg = ob.cfg;
        let n = ob.per_epoch;
        let np = self.p.len();
        self.order.shuffle(&mut self.rng);
        let mut epoch_loss = 0.0;
        let epoch_params = self.p.clone();
        for chunk in self.order[..n].chunks(ob.batch) {
            let half = chunk.len() / 2;
            let (ia, ib) = chunk.split_at(half.max(1));
            let frac_a = ia.len() as f64 / chunk.len() as f64;
            let p = &self.p;
            let part = |idx: &[usize], w: f64| {
                let mut g = vec![0.0; np];
                if idx.is_empty() {
                    return (0.0, g);
                }
                let l = ob.loss_and_grad(p, Some(idx), w, &mut g);
                (l * w, g)
            };
            let ((la, mut ga), (lb, gb)) =
                rayon::join(|| part(ia, frac_a), || part(ib, 1.0 - frac_a));
            add_into(&mut ga, &gb);
            epoch_loss += (la + lb) * chunk.len() as f64 / n as f64;
            let clip = clip_factor(&ga, cfg.clip);
            let progress = (self.adam.steps() + 1) as f64 / ob.total_steps as f64;
            let lr = cosine_lr(cfg.lr, progress);
            self.adam.update(&mut self.p, &ga, clip, lr);
        }
        // The epoch loss is measured along the way, so it belongs to the
        // parameters at the epoch's start (approximately); keep those.
        if epoch_loss.is_finite() && epoch_loss < self.best.0 {
            self.best = (epoch_loss, epoch_params);
        }
        self.last_loss = epoch_loss;
    }

    /// What a restart search ranks this run by under `ob`'s settings
    /// (lower is better; non-finite ranks last).
    pub fn rank(&self, ob: &Objective) -> f64 {
        match ob.cfg.restart_by {
            RestartScore::Loss if self.last_loss.is_finite() => self.last_loss,
            RestartScore::Loss => f64::INFINITY,
            RestartScore::Rollout => ob.rollout_score(&self.p),
        }
    }

    /// The loss and parameters to keep: the best epoch's, or the final
    /// parameters if their exact loss is at least as low.
    pub fn into_kept(self, ob: &Objective) -> (f64, Vec<f64>) {
        let np = self.p.len();
        let last = ob.loss_and_grad(&self.p, None, 1.0, &mut vec![0.0; np]);
        if last.is_finite() && last <= self.best.0 {
            (last, self.p)
        } else {
            self.best
        }
    }
}
