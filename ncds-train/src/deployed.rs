//! The deployed `no_std` f32 model behind a runtime-dimension interface.
//!
//! Query, rollout, evaluation and benchmarks all go through this, so the
//! numbers they report are the firmware's own.

use anyhow::{bail, Context, Result};
use ncds_embedded::blob::{AlignedBytes, Blob, Header};
use ncds_embedded::Dual;
use ncds_embedded::{Model, VelocityField};

/// Dimensions the tools are built for.
pub const SUPPORTED_DIMS: [usize; 6] = [2, 3, 4, 6, 7, 8];

/// A deployed model of any supported dimension.
pub trait Deployed: Send + Sync {
    /// Dimension.
    fn dim(&self) -> usize;
    /// Header.
    fn header(&self) -> &Header;
    /// `f(x)`, physical units.
    fn velocity(&self, x: &[f32]) -> Vec<f32>;
    /// Jacobian, row-major.
    fn jacobian(&self, x: &[f32]) -> Vec<f32>;
    /// `ψ(x)` in model coordinates (metric kind) or the normalized state.
    fn latent(&self, x: &[f32]) -> Vec<f32>;
    /// Anchor of the field in latent coordinates.
    fn latent_target(&self) -> Vec<f32>;
    /// `(ψ(x), J_ψ(x)·v)`: latent point and the exact (forward-mode)
    /// directional derivative of the latent map along `v` (physical units).
    fn latent_jvp(&self, x: &[f32], v: &[f32]) -> (Vec<f32>, Vec<f32>);
    /// Finite and within bounds.
    fn accepts(&self, x: &[f32]) -> bool;
    /// `f(x)` through the same generic code in `f64` (reference).
    fn velocity_f64(&self, x: &[f64]) -> Vec<f64>;
}

/// Scratch capacities the tools are built for: a model whose networks are
/// all at most [`SMALL_HMAX`] wide gets the small one, because every
/// `f(x)` zero-fills its scratch (about `2 · HMAX · 8` scalars per batch of
/// quadrature nodes), and at H = 100 that fill of a 512-wide buffer was a
/// measured tenth of the call.
pub const SMALL_HMAX: usize = 128;
/// The largest hidden width the tools accept.
pub const LARGE_HMAX: usize = 512;

struct Wrap<const D: usize, const H: usize>(Model<'static, D, H>);

impl<const D: usize, const H: usize> Deployed for Wrap<D, H> {
    fn dim(&self) -> usize {
        D
    }
    fn header(&self) -> &Header {
        self.0.header()
    }
    fn velocity(&self, x: &[f32]) -> Vec<f32> {
        velocity_dispatched(&self.0, &arr(x)).to_vec()
    }
    fn jacobian(&self, x: &[f32]) -> Vec<f32> {
        // Not dispatched: the dual-number path measured 2× slower built for
        // AVX2 (86 vs 33 µs at H = 100, Q = 8, default flow).
        self.0.jacobian(&arr(x)).iter().flatten().copied().collect()
    }
    fn latent(&self, x: &[f32]) -> Vec<f32> {
        let z = self.0.normalize(&arr(x));
        self.0.to_latent(&z).to_vec()
    }
    fn latent_target(&self) -> Vec<f32> {
        self.0.anchor().to_vec()
    }
    fn latent_jvp(&self, x: &[f32], v: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let mut xd = [Dual::<f32, 1>::constant(0.0); D];
        for k in 0..D {
            xd[k] = Dual { v: x[k], d: [v[k]] };
        }
        let y = self.0.to_latent(&self.0.normalize(&xd));
        (
            y.iter().map(|c| c.v).collect(),
            y.iter().map(|c| c.d[0]).collect(),
        )
    }
    fn accepts(&self, x: &[f32]) -> bool {
        self.0.accepts(&arr(x))
    }
    fn velocity_f64(&self, x: &[f64]) -> Vec<f64> {
        let mut a = [0.0f64; D];
        a.copy_from_slice(x);
        self.0.velocity_generic(&a).to_vec()
    }
}

/// `f(x)` through the core's portable code, compiled here a second time for
/// AVX2 and selected at run time when the CPU has it (`multiversion`): the
/// core stays portable and free of `unsafe`. The result is bit-identical to
/// the portable build's (tested): no operation is fused or reordered, only
/// executed on wider registers.
#[multiversion::multiversion(targets("x86_64+avx2+fma"))]
pub fn velocity_dispatched<const D: usize, const H: usize>(
    m: &Model<'_, D, H>,
    x: &[f32; D],
) -> [f32; D] {
    m.velocity_generic(x)
}

fn arr<const D: usize>(x: &[f32]) -> [f32; D] {
    let mut a = [0.0f32; D];
    a.copy_from_slice(x);
    a
}

/// Loads a blob's bytes. The aligned copy lives for the rest of the process
/// (a tool loads a handful of models), as flash would.
pub fn load_bytes(bytes: &[u8], what: &str) -> Result<Box<dyn Deployed>> {
    let header = Blob::parse_header(bytes).map_err(|e| anyhow::anyhow!("{what}: {e}"))?;
    let d = header.dim as usize;
    let aligned: &'static AlignedBytes = Box::leak(Box::new(AlignedBytes::new(bytes)));
    let b = aligned.as_bytes();
    let small = header.max_hidden() <= SMALL_HMAX;
    macro_rules! dims {
        ($($n:literal),*) => {
            match (d, small) {
                $(
                    ($n, true) => Box::new(Wrap::<$n, SMALL_HMAX>(Model::from_blob(b).map_err(|e| anyhow::anyhow!("{what}: {e}"))?)) as Box<dyn Deployed>,
                    ($n, false) => Box::new(Wrap::<$n, LARGE_HMAX>(Model::from_blob(b).map_err(|e| anyhow::anyhow!("{what}: {e}"))?)) as Box<dyn Deployed>,
                )*
                _ => bail!("{what}: dimension {d} is not one this build supports ({SUPPORTED_DIMS:?})"),
            }
        };
    }
    Ok(dims!(2, 3, 4, 6, 7, 8))
}

/// Loads a blob file.
pub fn load(path: &std::path::Path) -> Result<Box<dyn Deployed>> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    load_bytes(&bytes, &path.display().to_string())
}

/// Explicit Euler rollout, the integrator every tool and the robot rig use:
/// `x_{k+1} = x_k + dt · f(x_k)`, state kept in `f64`, `f` evaluated on the
/// `f32` state by the deployed model. Returns `steps + 1` states.
pub fn rollout(m: &dyn Deployed, x0: &[f64], dt: f64, steps: usize) -> Vec<Vec<f64>> {
    let mut x = x0.to_vec();
    let mut out = Vec::with_capacity(steps + 1);
    out.push(x.clone());
    for _ in 0..steps {
        let xf: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        let v = m.velocity(&xf);
        for (xk, vk) in x.iter_mut().zip(&v) {
            *xk += dt * *vk as f64;
        }
        out.push(x.clone());
    }
    out
}
