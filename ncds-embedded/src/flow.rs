//! A diffeomorphism `ψ: R^D → R^D` as a stack of coupling layers.
//!
//! Layer `k` splits the state into a conditioning set `A_k` and the rest
//! `B_k` (see [`in_conditioning_set`]) and maps each coordinate of `b` by a
//! monotone scalar bijection whose parameters its conditioner computes from
//! `a` ([`Coupling`]):
//! - affine: `b ↦ b ⊙ e^{s(a)} + t(a)` with `s = s_max · tanh(s_raw / s_max)`,
//!   a smooth bijection of `R^D` with a smooth inverse; the log-scales are
//!   bounded by `s_max`, which bounds the condition number of `J_ψ` by
//!   `e^{2 K s_max}` up to the shear terms;
//! - rational-quadratic spline ([`crate::spline`]): `K` bins on
//!   `[−B, B]`, the identity outside; a `C¹` bijection with a `C¹` inverse
//!   (derivatives continuous at the knots and at `±B`), which is all the
//!   default kind's convergence proof asks of `ψ`.
//!
//! Every layer is a bijection of `R^D`, and so is the stack.
//!
//! `D` is the length of the slices passed in; working memory comes from the
//! caller (the `*_scratch_len` functions say how much).

use crate::scratch::{padded, take};
use crate::spline::{self, Spline};
use crate::{Dual, MlpView, Real};
use serde::{Deserialize, Serialize};

/// The largest number of coupling layers.
pub const MAX_LAYERS: usize = 16;

/// Whether coordinate `i` of a `d`-dimensional state conditions layer `k`
/// (is in `A_k`). Alternates even/odd indices; for `d ≥ 4` also alternates
/// first/second half, so that every pair of coordinates interacts.
#[inline(always)]
pub fn in_conditioning_set(k: usize, i: usize, d: usize) -> bool {
    let pattern = if d >= 4 { k % 4 } else { k % 2 };
    match pattern {
        0 => i.is_multiple_of(2),
        1 => !i.is_multiple_of(2),
        2 => i < d / 2,
        _ => i >= d / 2,
    }
}

/// Sizes `(|A_k|, |B_k|)` of layer `k`.
pub fn split_sizes(k: usize, d: usize) -> (usize, usize) {
    let na = (0..d).filter(|&i| in_conditioning_set(k, i, d)).count();
    (na, d - na)
}

/// The most conditioner outputs a layer may have (`|B_k|` times
/// [`Coupling::raw_per_coordinate`]): bounds the working memory of a flow
/// evaluation, which [`crate::model::Model::from_blob`] takes on the stack
/// to compute `ψ(x*)`.
pub const MAX_CONDITIONER_OUTPUTS: usize = 1024;

/// The scalar bijection a coupling layer applies to each transformed
/// coordinate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Coupling {
    /// `b ↦ b e^{s} + t`, the conditioner giving `(s_raw, t)`; outputs
    /// `[s_raw of each b…, t of each b…]`.
    Affine,
    /// A monotone rational-quadratic spline ([`Spline`]) with `bins` bins
    /// on `[−bound, bound]`, the identity outside; outputs
    /// [`spline::raw_len`]`(bins)` raw values per transformed coordinate,
    /// coordinate by coordinate.
    Spline {
        /// Bins `K` (2 ..= [`spline::MAX_BINS`]).
        bins: u8,
        /// Half-width `B` of the interval the spline reshapes (model
        /// coordinates).
        bound: f32,
    },
}

impl Coupling {
    /// Conditioner outputs per transformed coordinate.
    pub fn raw_per_coordinate(self) -> usize {
        match self {
            Coupling::Affine => 2,
            Coupling::Spline { bins, .. } => spline::raw_len(bins as usize),
        }
    }

    /// The most conditioner outputs any layer has at dimension `d`: `P`
    /// per transformed coordinate, and no layer transforms more than
    /// `⌈d/2⌉` coordinates.
    pub fn max_outputs(self, d: usize) -> usize {
        self.raw_per_coordinate() * d.div_ceil(2)
    }
}

/// Borrowed coupling layers.
#[derive(Clone, Debug)]
pub struct CouplingFlow<'a> {
    /// Conditioner of each layer: `|A_k| → H → H → P|B_k|`, `P` =
    /// [`Coupling::raw_per_coordinate`].
    pub layers: heapless::Vec<MlpView<'a>, MAX_LAYERS>,
    /// Bound on each log-scale (affine couplings).
    pub max_log_scale: f32,
    /// The layers' scalar bijection.
    pub coupling: Coupling,
}

/// What [`CouplingFlow::forward_traced`] keeps of each layer for
/// [`CouplingFlow::pullback`], in caller memory: its input and, per
/// transformed coordinate, the slope `∂b'/∂b` (`e^s`, or the spline's
/// `g'(b)`); for affine layers the slope `1 − (s / s_max)²` of the
/// log-scale bound; and for a layer conditioned on a single coordinate `a`
/// the derivatives in `a` (`∂s/∂a`, `∂t/∂a`, or the spline's `∂g/∂a`), so
/// the pullback needs no network call there. Each array is `layers × D`,
/// row `k` for layer `k`.
#[derive(Debug)]
pub struct FlowTrace<'s, T> {
    inputs: &'s mut [T],
    scale: &'s mut [T],
    bound_slope: &'s mut [T],
    ds_da: &'s mut [T],
    dt_da: &'s mut [T],
}

impl<'s, T> FlowTrace<'s, T> {
    /// Scalars a trace of `layers` layers at dimension `d` takes.
    pub const fn len(layers: usize, d: usize) -> usize {
        5 * padded(layers * d)
    }

    /// A trace in the first [`Self::len`] scalars cut off `rest`.
    pub fn new(rest: &mut &'s mut [T], layers: usize, d: usize) -> Self {
        let n = layers * d;
        Self {
            inputs: take(rest, n),
            scale: take(rest, n),
            bound_slope: take(rest, n),
            ds_da: take(rest, n),
            dt_da: take(rest, n),
        }
    }
}

/// Gathers `z[A_k]` into `a`; returns `|A_k|`.
#[inline(always)]
fn gather<T: Real>(z: &[T], k: usize, a: &mut [T]) -> usize {
    let d = z.len();
    let mut na = 0;
    for (i, &zi) in z.iter().enumerate() {
        if in_conditioning_set(k, i, d) {
            a[na] = zi;
            na += 1;
        }
    }
    na
}

/// The indices of `B_k`, in order.
#[inline(always)]
fn transformed(k: usize, d: usize) -> impl Iterator<Item = usize> {
    (0..d).filter(move |&i| !in_conditioning_set(k, i, d))
}

// The spline steps are kept out of line on the MCU, one function per knot
// capacity (`with_spline_knots!`): their knot arrays then take stack only
// while a spline layer runs, and only its capacity's, not in every `f(x)`
// frame (measured: 1.0 KB of stack for an affine model's `f(x)` this way,
// 3.4 KB with them inlined; 1.3 KB for a 4-bin model's, 4.0 KB with
// every capacity's steps in one function).

/// `(g(b), g'(b))` for the spline of transformed coordinate `j`, from a
/// layer's raw outputs `o` (`(b, 1)` if the settings are invalid, which
/// validation rules out).
#[inline(always)]
fn spline_forward<T: Real>(o: &[T], j: usize, bins: u8, bound: f32, b: T) -> (T, T) {
    let p = spline::raw_len(bins as usize);
    let raw = &o[j * p..(j + 1) * p];
    crate::with_spline_knots!(bins as usize, |N| spline_forward_in::<T, N>(
        raw, bins, bound, b
    ))
}

/// [`spline_forward`] on a spline with room for `N` knots.
#[cfg_attr(target_arch = "x86_64", inline(always))]
#[cfg_attr(not(target_arch = "x86_64"), inline(never))]
fn spline_forward_in<T: Real, const N: usize>(raw: &[T], bins: u8, bound: f32, b: T) -> (T, T) {
    let s: Option<Spline<T, N>> = Spline::new(raw, bins as usize, bound);
    s.map_or((b, T::from_f32(1.0)), |g| g.forward(b))
}

/// `g⁻¹(y)` for the spline of transformed coordinate `j`, as [`spline_forward`].
#[inline(always)]
fn spline_inverse<T: Real>(o: &[T], j: usize, bins: u8, bound: f32, y: T) -> T {
    let p = spline::raw_len(bins as usize);
    let raw = &o[j * p..(j + 1) * p];
    crate::with_spline_knots!(bins as usize, |N| spline_inverse_in::<T, N>(
        raw, bins, bound, y
    ))
}

/// [`spline_inverse`] on a spline with room for `N` knots.
#[cfg_attr(target_arch = "x86_64", inline(always))]
#[cfg_attr(not(target_arch = "x86_64"), inline(never))]
fn spline_inverse_in<T: Real, const N: usize>(raw: &[T], bins: u8, bound: f32, y: T) -> T {
    let s: Option<Spline<T, N>> = Spline::new(raw, bins as usize, bound);
    s.map_or(y, |g| g.inverse(y))
}

/// `(g(b), g'(b), ∂g/∂θ · δθ)` of the spline of raw outputs `raw` with
/// tangent `d_raw`: the map, its slope in `b`, and its change along the
/// conditioner's tangent, by one dual-number pass. The first two are the
/// bits [`Spline::forward`] gives (dual arithmetic repeats the primal's
/// operations).
#[inline(always)]
fn spline_jvp<T: Real>(raw: &[T], d_raw: &[T], b: T, bins: u8, bound: f32) -> Option<(T, T, T)> {
    crate::with_spline_knots!(bins as usize, |N| spline_jvp_in::<
        T,
        N,
        { spline::raw_len(N - 1) },
    >(raw, d_raw, b, bins, bound))
}

/// [`spline_jvp`] on a spline with room for `N` knots and `R` raw outputs.
#[cfg_attr(target_arch = "x86_64", inline(always))]
#[cfg_attr(not(target_arch = "x86_64"), inline(never))]
fn spline_jvp_in<T: Real, const N: usize, const R: usize>(
    raw: &[T],
    d_raw: &[T],
    b: T,
    bins: u8,
    bound: f32,
) -> Option<(T, T, T)> {
    let mut lifted = [Dual::<T, 1>::constant(T::zero()); R];
    for (l, (&v, &dv)) in lifted.iter_mut().zip(raw.iter().zip(d_raw)) {
        *l = Dual { v, d: [dv] };
    }
    let s: Spline<Dual<T, 1>, N> = Spline::new(lifted.get(..raw.len())?, bins as usize, bound)?;
    let (y, dy) = s.forward(Dual::constant(b));
    Some((y.v, dy.v, y.d[0]))
}

impl CouplingFlow<'_> {
    /// The widest conditioner.
    fn hidden(&self) -> usize {
        self.layers.iter().map(|n| n.hidden).max().unwrap_or(0)
    }

    /// Conditioner outputs at dimension `d`, at most.
    fn outputs_len(&self, d: usize) -> usize {
        self.coupling.max_outputs(d)
    }

    /// Scratch scalars [`Self::forward`] needs at dimension `d`.
    pub fn forward_scratch_len(&self, d: usize) -> usize {
        padded(d) + padded(self.outputs_len(d)) + 2 * padded(self.hidden())
    }

    /// Scratch scalars [`Self::forward_traced`] and [`Self::pullback`] each
    /// need at dimension `d` (the trace itself not included).
    pub fn traced_scratch_len(&self, d: usize) -> usize {
        2 * padded(d) + 2 * padded(self.outputs_len(d)) + 4 * padded(self.hidden())
    }

    /// `z = ψ(x)` (both `D` long).
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn forward<T: Real>(&self, x: &[T], z: &mut [T], scratch: &mut [T]) {
        let d = x.len();
        z.copy_from_slice(x);
        let p = self.coupling.raw_per_coordinate();
        let mut rest = scratch;
        let a = take(&mut rest, d);
        let o = take(&mut rest, self.outputs_len(d));
        for (k, net) in self.layers.iter().enumerate() {
            let na = gather(z, k, a);
            let nb = d - na;
            net.eval(&a[..na], &mut o[..p * nb], rest);
            match self.coupling {
                Coupling::Affine => {
                    for (j, i) in transformed(k, d).enumerate() {
                        let s = self.log_scale(o[j]);
                        z[i] = z[i] * s.exp() + o[nb + j];
                    }
                }
                Coupling::Spline { bins, bound } => {
                    for (j, i) in transformed(k, d).enumerate() {
                        z[i] = spline_forward(o, j, bins, bound, z[i]).0;
                    }
                }
            }
        }
    }

    /// `x = ψ⁻¹(z)` (both `D` long), exact up to rounding: the layers in
    /// reverse, each inverting its bijection of `b` with `a` unchanged by
    /// the layer (affine: `b = (b' − t(a)) ⊙ e^{−s(a)}`; spline:
    /// [`Spline::inverse`]); `scratch` as for [`Self::forward`].
    pub fn inverse<T: Real>(&self, z: &[T], x: &mut [T], scratch: &mut [T]) {
        let d = z.len();
        x.copy_from_slice(z);
        let p = self.coupling.raw_per_coordinate();
        let mut rest = scratch;
        let a = take(&mut rest, d);
        let o = take(&mut rest, self.outputs_len(d));
        for (k, net) in self.layers.iter().enumerate().rev() {
            let na = gather(x, k, a);
            let nb = d - na;
            net.eval(&a[..na], &mut o[..p * nb], rest);
            match self.coupling {
                Coupling::Affine => {
                    for (j, i) in transformed(k, d).enumerate() {
                        let s = self.log_scale(o[j]);
                        x[i] = (x[i] - o[nb + j]) * (-s).exp();
                    }
                }
                Coupling::Spline { bins, bound } => {
                    for (j, i) in transformed(k, d).enumerate() {
                        x[i] = spline_inverse(o, j, bins, bound, x[i]);
                    }
                }
            }
        }
    }

    /// `z = ψ(x)`, keeping in `trace` what [`Self::pullback`] needs at `x`.
    /// Same `z` as [`Self::forward`], bit for bit.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn forward_traced<T: Real>(
        &self,
        x: &[T],
        z: &mut [T],
        trace: &mut FlowTrace<'_, T>,
        scratch: &mut [T],
    ) {
        let d = x.len();
        z.copy_from_slice(x);
        let one = T::from_f32(1.0);
        let p = self.coupling.raw_per_coordinate();
        let mut rest = scratch;
        let a = take(&mut rest, d);
        let o = take(&mut rest, self.outputs_len(d));
        let d_o = take(&mut rest, self.outputs_len(d));
        for (k, net) in self.layers.iter().enumerate() {
            let row = k * d..(k + 1) * d;
            trace.inputs[row.clone()].copy_from_slice(z);
            let na = gather(z, k, a);
            let nb = d - na;
            let outs = p * nb;
            if na == 1 {
                // One conditioning coordinate: its tangent costs one more
                // lane now and spares the pullback a network evaluation.
                net.eval_jvp(&a[..1], &[one], &mut o[..outs], &mut d_o[..outs], rest);
            } else {
                net.eval(&a[..na], &mut o[..outs], rest);
                d_o[..outs].fill(T::zero());
            }
            let scale = &mut trace.scale[row.clone()];
            let bound_slope = &mut trace.bound_slope[row.clone()];
            let ds_da = &mut trace.ds_da[row.clone()];
            let dt_da = &mut trace.dt_da[row];
            match self.coupling {
                Coupling::Affine => {
                    for (j, i) in transformed(k, d).enumerate() {
                        let (s, slope) = self.log_scale_and_slope(o[j]);
                        let es = s.exp();
                        scale[j] = es;
                        bound_slope[j] = slope;
                        ds_da[j] = d_o[j] * slope;
                        dt_da[j] = d_o[nb + j];
                        z[i] = z[i] * es + o[nb + j];
                    }
                }
                Coupling::Spline { bins, bound } => {
                    // `scale` holds g'(b); with one conditioning coordinate
                    // `dt_da` holds the change of g(b) per unit of it (the
                    // dual pass); with more the pullback takes the tangent
                    // itself, and the plain spline gives the same bits.
                    for (j, i) in transformed(k, d).enumerate() {
                        if na == 1 {
                            let raw = j * p..(j + 1) * p;
                            if let Some((y, dy, dg)) =
                                spline_jvp(&o[raw.clone()], &d_o[raw], z[i], bins, bound)
                            {
                                z[i] = y;
                                scale[j] = dy;
                                dt_da[j] = dg;
                            }
                        } else {
                            (z[i], scale[j]) = spline_forward(o, j, bins, bound, z[i]);
                        }
                    }
                }
            }
        }
    }

    /// `w ← J_ψ(x)⁻¹ w`, where `trace` is from [`Self::forward_traced`] at `x`:
    /// maps a velocity in `y` back to `x` without forming or inverting `J_ψ`.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    pub fn pullback<T: Real>(&self, trace: &FlowTrace<'_, T>, w: &mut [T], scratch: &mut [T]) {
        let d = w.len();
        let p = self.coupling.raw_per_coordinate();
        let mut rest = scratch;
        let a = take(&mut rest, d);
        let da = take(&mut rest, d);
        let o = take(&mut rest, self.outputs_len(d));
        let d_o = take(&mut rest, self.outputs_len(d));
        for (k, net) in self.layers.iter().enumerate().rev() {
            let row = k * d..(k + 1) * d;
            let z = &trace.inputs[row.clone()];
            let na = gather(z, k, a);
            gather(w, k, da);
            let nb = d - na;
            let scale = &trace.scale[row.clone()];
            match self.coupling {
                Coupling::Affine => {
                    if na == 1 {
                        let (ds_da, dt_da) = (&trace.ds_da[row.clone()], &trace.dt_da[row]);
                        for j in 0..nb {
                            d_o[j] = ds_da[j] * da[0];
                            d_o[nb + j] = dt_da[j] * da[0];
                        }
                    } else {
                        let bound_slope = &trace.bound_slope[row];
                        net.eval_jvp(
                            &a[..na],
                            &da[..na],
                            &mut o[..2 * nb],
                            &mut d_o[..2 * nb],
                            rest,
                        );
                        for j in 0..nb {
                            d_o[j] = d_o[j] * bound_slope[j];
                        }
                    }
                    for (j, i) in transformed(k, d).enumerate() {
                        let es = scale[j];
                        w[i] = (w[i] - z[i] * es * d_o[j] - d_o[nb + j]) / es;
                    }
                }
                Coupling::Spline { bins, bound } => {
                    // b' = g(b; θ(a)): δb = (δb' − ∂g/∂θ · J_θ δa) / g'(b).
                    if na == 1 {
                        let dt_da = &trace.dt_da[row];
                        for (j, i) in transformed(k, d).enumerate() {
                            w[i] = (w[i] - dt_da[j] * da[0]) / scale[j];
                        }
                    } else {
                        net.eval_jvp(
                            &a[..na],
                            &da[..na],
                            &mut o[..p * nb],
                            &mut d_o[..p * nb],
                            rest,
                        );
                        for (j, i) in transformed(k, d).enumerate() {
                            let raw = j * p..(j + 1) * p;
                            if let Some((_, _, dg)) =
                                spline_jvp(&o[raw.clone()], &d_o[raw], z[i], bins, bound)
                            {
                                w[i] = (w[i] - dg) / scale[j];
                            }
                        }
                    }
                }
            }
        }
    }

    /// The bounded log-scale `s = s_max · tanh(raw / s_max)`.
    #[inline(always)]
    fn log_scale<T: Real>(&self, raw: T) -> T {
        self.log_scale_and_slope(raw).0
    }

    /// `s` and its slope `ds/draw = s_max · (1 − tanh²(raw / s_max)) / s_max`,
    /// with both factors applied as stored `f32` constants, exactly as the
    /// chain rule through [`Self::log_scale`] has them.
    #[inline(always)]
    fn log_scale_and_slope<T: Real>(&self, raw: T) -> (T, T) {
        let m = self.max_log_scale;
        let t = raw.scale(1.0 / m).tanh();
        let slope = (T::from_f32(1.0) - t * t).scale(1.0 / m).scale(m);
        (t.scale(m), slope)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::mlp_param_count;
    use crate::{Activation, Dual};

    const SPREAD: f32 = 0.8;
    const SPLINE: Coupling = Coupling::Spline {
        bins: 6,
        bound: 1.6,
    };

    /// Random conditioners for a 3-D flow of 4 layers: they alternate
    /// between one and two conditioning coordinates, so both pullback
    /// paths run. `spread` scales the weights.
    fn params(
        rng: &mut crate::TestRng,
        coupling: Coupling,
        spread: f32,
    ) -> std::vec::Vec<std::vec::Vec<f32>> {
        (0..4)
            .map(|k| {
                let (na, nb) = split_sizes(k, 3);
                let outs = coupling.raw_per_coordinate() * nb;
                (0..mlp_param_count(na, 10, outs))
                    .map(|_| spread * rng.next_f32())
                    .collect()
            })
            .collect()
    }

    fn flow(p: &[std::vec::Vec<f32>], coupling: Coupling) -> CouplingFlow<'_> {
        let mut layers = heapless::Vec::new();
        for (k, w) in p.iter().enumerate() {
            let (na, nb) = split_sizes(k, 3);
            let outs = coupling.raw_per_coordinate() * nb;
            let view = MlpView::from_slice(w, na, 10, outs, Activation::Tanh).unwrap();
            layers.push(view).unwrap();
        }
        CouplingFlow {
            layers,
            max_log_scale: 1.5,
            coupling,
        }
    }

    #[test]
    fn no_layer_transforms_more_than_half_the_coordinates_rounded_up() {
        for d in 2..=64 {
            for k in 0..MAX_LAYERS {
                assert!(split_sizes(k, d).1 <= d.div_ceil(2), "d {d} layer {k}");
            }
        }
    }

    /// `‖J_ψ(x)⁻¹‖_∞` in `f64`, by the pullback of the unit vectors.
    fn inverse_jacobian_norm(f: &CouplingFlow<'_>, x: [f64; 3]) -> f64 {
        let n = FlowTrace::<f64>::len(4, 3) + f.traced_scratch_len(3);
        let mut s = std::vec![0.0f64; n];
        let mut rest = &mut s[..];
        let mut trace = FlowTrace::new(&mut rest, 4, 3);
        let mut y = [0.0f64; 3];
        f.forward_traced(&x, &mut y, &mut trace, rest);
        let mut rows = [0.0f64; 3];
        for k in 0..3 {
            let mut w = [0.0f64; 3];
            w[k] = 1.0;
            f.pullback(&trace, &mut w, rest);
            for i in 0..3 {
                rows[i] += w[i].abs();
            }
        }
        rows.into_iter().fold(0.0, f64::max)
    }

    #[test]
    fn spline_flows_invert_in_f32_including_the_tails() {
        // Weights of spread 0.8 give raw outputs of a few units: bins of
        // widths and slopes far apart, some nearly flat. Points out to
        // ±2.4 cross the bound ±1.6. The f32 forward rounds `y` by about an
        // ulp; the inverse may add a few ulps per layer, each magnified by
        // no more than the inverse map's slope: |x − ψ⁻¹(ψ(x))| ≤ 4 ε
        // (B + ‖y‖) (1 + ‖J_ψ⁻¹‖) per layer (the worst case measured is an
        // eighth of it).
        let mut worst = 0.0f64;
        let mut tails = 0;
        for seed in 0..10 {
            let p = params(&mut crate::TestRng::new(seed), SPLINE, SPREAD);
            let f = flow(&p, SPLINE);
            let mut s = std::vec![0.0f32; f.forward_scratch_len(3)];
            let mut rng = crate::TestRng::new(100 + seed);
            for _ in 0..200 {
                let x: [f32; 3] = core::array::from_fn(|_| 2.4 * rng.next_f32());
                tails += x.iter().filter(|v| v.abs() > 1.6).count();
                let (mut y, mut back) = ([0.0f32; 3], [0.0f32; 3]);
                f.forward(&x, &mut y, &mut s);
                f.inverse(&y, &mut back, &mut s);
                let ynorm = y.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
                let slope = inverse_jacobian_norm(&f, x.map(|v| v as f64));
                let bound = 4.0 * 4.0 * f32::EPSILON as f64 * (1.6 + ynorm) * (1.0 + slope);
                for k in 0..3 {
                    assert!(back[k].is_finite());
                    worst = worst.max((back[k] - x[k]).abs() as f64 / bound);
                }
            }
        }
        assert!(tails > 500, "{tails} coordinates in the tails");
        assert!(worst <= 1.0, "worst round-trip error {worst} of the bound");
    }

    #[test]
    fn the_spline_flows_dual_jacobian_matches_finite_differences() {
        let p = params(&mut crate::TestRng::new(4), SPLINE, 1.5);
        let f = flow(&p, SPLINE);
        let mut s64 = std::vec![0.0f64; 200];
        let mut sd = std::vec![Dual::<f64, 3>::constant(0.0); 200];
        for x in [[0.3f64, -0.7, 1.1], [-1.5, 0.2, 0.05], [2.0, 1.2, -1.9]] {
            let xd: [Dual<f64, 3>; 3] = core::array::from_fn(|k| Dual::variable(x[k], k));
            let mut yd = [Dual::<f64, 3>::constant(0.0); 3];
            f.forward(&xd, &mut yd, &mut sd);
            for k in 0..3 {
                let h = 1e-6;
                let (mut up, mut dn) = (x, x);
                up[k] += h;
                dn[k] -= h;
                let (mut yu, mut yn) = ([0.0f64; 3], [0.0f64; 3]);
                f.forward(&up, &mut yu, &mut s64);
                f.forward(&dn, &mut yn, &mut s64);
                for i in 0..3 {
                    let fd = (yu[i] - yn[i]) / (2.0 * h);
                    assert!(
                        (yd[i].d[k] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                        "{x:?} ∂{i}/∂{k}: {} vs {fd}",
                        yd[i].d[k]
                    );
                }
            }
        }
    }

    #[test]
    fn traced_forward_is_the_forward_and_pullback_inverts_the_jacobian() {
        for coupling in [Coupling::Affine, SPLINE] {
            traced_forward_and_pullback(coupling);
        }
    }

    fn traced_forward_and_pullback(coupling: Coupling) {
        let p = params(&mut crate::TestRng::new(3), coupling, 0.6);
        let f = flow(&p, coupling);
        assert_eq!(split_sizes(0, 3).0, 2);
        assert_eq!(split_sizes(1, 3).0, 1);
        let n = FlowTrace::<f32>::len(4, 3) + f.traced_scratch_len(3);
        let mut s32 = std::vec![0.0f32; n];
        let mut s64 = std::vec![0.0f64; n];
        let mut sd = std::vec![Dual::<f64, 3>::constant(0.0); n];
        for x in [[0.3f64, -0.7, 1.1], [-1.5, 0.2, 0.05], [2.0, 2.0, -2.0]] {
            let xf = x.map(|v| v as f32);
            let (mut y0, mut y1) = ([0.0f32; 3], [0.0f32; 3]);
            {
                let mut rest = &mut s32[..];
                let mut trace = FlowTrace::new(&mut rest, 4, 3);
                f.forward_traced(&xf, &mut y1, &mut trace, rest);
            }
            f.forward(&xf, &mut y0, &mut s32);
            assert_eq!(y0.map(f32::to_bits), y1.map(f32::to_bits));
            // J_ψ by forward mode in f64; then J_ψ · pullback(w) must give w back.
            let xd: [Dual<f64, 3>; 3] = core::array::from_fn(|k| Dual::variable(x[k], k));
            let mut yd = [Dual::<f64, 3>::constant(0.0); 3];
            f.forward(&xd, &mut yd, &mut sd);
            let mut u = [0.4f64, -1.3, 0.9];
            let w = u;
            let mut rest = &mut s64[..];
            let mut tr = FlowTrace::new(&mut rest, 4, 3);
            let mut y = [0.0f64; 3];
            f.forward_traced(&x, &mut y, &mut tr, rest);
            f.pullback(&tr, &mut u, rest);
            for i in 0..3 {
                let back: f64 = (0..3).map(|k| yd[i].d[k] * u[k]).sum();
                assert!((back - w[i]).abs() < 1e-12, "row {i}: {back} vs {}", w[i]);
            }
        }
    }
}
