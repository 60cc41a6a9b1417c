//! The stand-in model the loop tests run the controller on, and its
//! check. Each test module uses part of it.
#![allow(dead_code)]

use firmware_sim::{Check, Policy};

/// The check of a stand-in model on the box `±bound`.
pub fn check_box(x: &[f32], bound: f32) -> Check {
    if x.iter().any(|c| !c.is_finite()) {
        Check::NonFinite
    } else if x.iter().any(|c| c.abs() > bound) {
        Check::OutOfBounds
    } else {
        Check::Accepted
    }
}

/// `v = A x` with a fixed non-symmetric `A`, bounds ±100: a stand-in model.
pub struct Linear {
    dim: usize,
    lo: Vec<f32>,
    hi: Vec<f32>,
}

impl Linear {
    /// The model on `dim` components.
    pub fn new(dim: usize) -> Self {
        Linear {
            dim,
            lo: vec![-100.0; dim],
            hi: vec![100.0; dim],
        }
    }
}

impl Policy for Linear {
    fn dim(&self) -> usize {
        self.dim
    }
    fn check(&self, x: &[f32]) -> Check {
        check_box(x, 100.0)
    }
    fn velocity(&mut self, x: &[f32], v: &mut [f32]) {
        for i in 0..self.dim {
            v[i] = -1.5 * x[i] + 0.25 * x[(i + 1) % self.dim];
        }
    }
    fn model_id(&self) -> u32 {
        0x1234_5678
    }
    fn bounds(&self) -> (&[f32], &[f32]) {
        (&self.lo, &self.hi)
    }
    fn unit(&self) -> &str {
        "mm"
    }
}

/// `f(x)` of the stand-in model.
pub fn expected_velocity(x: &[f32]) -> Vec<f32> {
    let mut p = Linear::new(x.len());
    let mut v = vec![0.0; x.len()];
    p.velocity(x, &mut v);
    v
}
