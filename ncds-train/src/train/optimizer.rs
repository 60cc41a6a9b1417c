//! Adam with gradient-norm clipping and a cosine learning-rate schedule.

/// Adam's moment estimates and step count for one parameter vector.
#[derive(Clone, Debug)]
pub struct Adam {
    m1: Vec<f64>,
    m2: Vec<f64>,
    steps: usize,
}

impl Adam {
    /// Decay of the first moment.
    pub const BETA1: f64 = 0.9;
    /// Decay of the second moment.
    pub const BETA2: f64 = 0.999;
    /// Added to the second moment's root.
    pub const EPS: f64 = 1e-8;

    /// Zero moments for `n` parameters.
    pub fn new(n: usize) -> Self {
        Self {
            m1: vec![0.0; n],
            m2: vec![0.0; n],
            steps: 0,
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// One step on `p` along the gradient `g · g_scale` at learning rate `lr`.
    pub fn update(&mut self, p: &mut [f64], g: &[f64], g_scale: f64, lr: f64) {
        let (b1, b2) = (Self::BETA1, Self::BETA2);
        self.steps += 1;
        let c1 = 1.0 - b1.powi(self.steps as i32);
        let c2 = 1.0 - b2.powi(self.steps as i32);
        for k in 0..p.len() {
            let g = g[k] * g_scale;
            self.m1[k] = b1 * self.m1[k] + (1.0 - b1) * g;
            self.m2[k] = b2 * self.m2[k] + (1.0 - b2) * g * g;
            p[k] -= lr * (self.m1[k] / c1) / ((self.m2[k] / c2).sqrt() + Self::EPS);
        }
    }
}

/// The factor that scales `g` to norm `max_norm` if it is longer (else 1).
pub fn clip_factor(g: &[f64], max_norm: f64) -> f64 {
    let norm = g.iter().map(|g| g * g).sum::<f64>().sqrt();
    if norm > max_norm {
        max_norm / norm
    } else {
        1.0
    }
}

/// The learning rate at `progress` ∈ [0, 1] of the schedule: `peak`
/// cosine-decayed to 1 % of it.
pub fn cosine_lr(peak: f64, progress: f64) -> f64 {
    peak * (0.01 + 0.99 * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_steps_move_each_parameter_by_the_learning_rate_against_its_gradient_sign() {
        // Bias-corrected, Adam's first step is lr · sign(g) (up to EPS).
        let mut adam = Adam::new(2);
        let mut p = vec![1.0, -1.0];
        adam.update(&mut p, &[4.0, -0.01], 1.0, 0.1);
        assert!(
            (p[0] - 0.9).abs() < 1e-6 && (p[1] + 0.9).abs() < 1e-5,
            "{p:?}"
        );
        assert_eq!(adam.steps(), 1);
    }

    #[test]
    fn clipping_and_schedule_hit_their_ends() {
        assert_eq!(clip_factor(&[3.0, 4.0], 10.0), 1.0);
        assert!((clip_factor(&[3.0, 4.0], 1.0) - 0.2).abs() < 1e-15);
        assert_eq!(cosine_lr(2.0, 0.0), 2.0);
        assert!((cosine_lr(2.0, 1.0) - 0.02).abs() < 1e-15);
    }
}
