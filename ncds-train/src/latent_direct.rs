//! The direct default-kind model that a latent model is
//! (docs/method.md, "Latent: theorem…", *Relation to the direct kind*).
//!
//! With `k ≥ ε` and a Jacobian network at least as wide, the direct
//! network that reads only `z`, puts the latent network's `J(z)` (and skew
//! entries) in its `z × z` block, the constant `√(k − ε) I` in its `n × n`
//! block and zeros elsewhere has `Ĵ = diag(Ĵ_z(z), −k I)` at every node, so
//! with the same flow its `f(x)` is the latent model's. So the direct
//! kind contains every such latent model: on the training demos it can
//! always fit as closely.

use crate::net::Net;
use crate::train::Trained;
use anyhow::{bail, ensure, Context, Result};
use ncds_embedded::blob::{FieldKind, Header, ModelKind};

/// Index of the skew entry `(i, j)`, `i < j`, among a `dim`-dimensional
/// field's raw outputs: after the `dim²` entries of `J`, the strict upper
/// triangle row by row (`ncds_embedded::field::JacobianForm::apply`).
pub fn skew_index(i: usize, j: usize, dim: usize) -> usize {
    dim * dim + (0..i).map(|r| dim - 1 - r).sum::<usize>() + (j - i - 1)
}

/// The direct model (latent option off, Jacobian network `hidden` wide,
/// everything else `latent`'s) whose `f(x)` is `latent`'s: an error naming
/// the reason where none exists (not a latent network model, `k < ε`, a
/// narrower network, the unconstrained ablation).
pub fn as_direct(latent: &Trained, hidden: usize) -> Result<Trained> {
    let lh = &latent.net.header;
    let Some(spec) = lh.latent else {
        bail!("not a latent model (no latent option in its header)");
    };
    ensure!(
        lh.kind == ModelKind::Metric && lh.field == FieldKind::Network,
        "only the default kind's network field has a direct form"
    );
    ensure!(
        !lh.unconstrained,
        "the unconstrained ablation has no Ĵ to match"
    );
    let (big, d) = (lh.dim as usize, spec.dim as usize);
    let c2 = spec.decay as f64 - lh.eps as f64;
    ensure!(
        c2 >= 0.0,
        "decay k = {} is below ε = {}: every direct field contracts at ε or faster",
        spec.decay,
        lh.eps
    );
    ensure!(
        hidden >= lh.hidden as usize,
        "a {hidden}-wide network cannot hold the latent one's {} hidden units",
        lh.hidden
    );
    let net = Net::new(Header {
        latent: None,
        hidden: hidden as u16,
        ..lh.clone()
    });
    let mut p = vec![0.0; net.len];
    let (ls, ds) = (latent.net.field.net, net.field.net);
    let [lw1, lb1, lw2, lb2, lw3, lb3] = ls.blocks(&latent.params[latent.net.field_range.clone()]);
    let [w1, b1, w2, b2, w3, b3] = ds.blocks_mut(&mut p[net.field_range.clone()]);
    let lhid = ls.hidden;
    // Hidden units beyond the latent network's have no outgoing weights,
    // so they feed nothing whatever the activation gives them; neither do
    // the inputs `n`.
    for i in 0..d {
        w1[i * hidden..i * hidden + lhid].copy_from_slice(&lw1[i * lhid..(i + 1) * lhid]);
    }
    b1[..lhid].copy_from_slice(lb1);
    for g in 0..lhid {
        w2[g * hidden..g * hidden + lhid].copy_from_slice(&lw2[g * lhid..(g + 1) * lhid]);
    }
    b2[..lhid].copy_from_slice(lb2);
    for (o, to) in output_map(d, big, lh.skew).into_iter().enumerate() {
        for h in 0..lhid {
            w3[h * ds.outputs + to] = lw3[h * ls.outputs + o];
        }
        b3[to] = lb3[o];
    }
    for r in d..big {
        b3[r * big + r] = c2.sqrt();
    }
    let (Some(lf), Some(df)) = (&latent.net.flow, &net.flow) else {
        bail!("a latent model without a flow");
    };
    let (Some(lf), Some(df)) = (lf.layers.first(), df.layers.first()) else {
        bail!("a flow without layers");
    };
    let (lf, df) = (lf.range.start, df.range.start);
    ensure!(
        latent.params.len() - lf == net.len - df,
        "the two flows differ in size"
    );
    p[df..].copy_from_slice(&latent.params[lf..]);
    Ok(Trained {
        net,
        params: p,
        seconds: 0.0,
        manifold_data: None,
    })
}

/// For each raw output of a `d`-dimensional field, its index among a
/// `big`-dimensional one's: `J`'s entry `(r, c)` stays `(r, c)`, skew entry
/// `(i, j)` stays `(i, j)`.
fn output_map(d: usize, big: usize, skew: bool) -> Vec<usize> {
    let mut map: Vec<usize> = (0..d * d).map(|o| (o / d) * big + o % d).collect();
    if skew {
        for i in 0..d {
            for j in i + 1..d {
                map.push(skew_index(i, j, big));
            }
        }
    }
    map
}

/// A blob's model as the trainer holds it (the weights widened to `f64`),
/// for [`as_direct`]: `what` names the blob in the error.
pub fn trained_from_blob(bytes: &[u8], what: &str) -> Result<Trained> {
    let b = ncds_embedded::blob::Blob::parse(bytes)
        .with_context(|| format!("{what}: not a valid model blob"))?;
    ensure!(
        b.header.kind != ModelKind::Seds,
        "{what}: a SEDS blob has no network"
    );
    Ok(Trained {
        net: Net::new(b.header.clone()),
        params: b.weights.iter().map(|&w| w as f64).collect(),
        seconds: 0.0,
        manifold_data: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skew_index_enumerates_the_strict_upper_triangle_row_by_row() {
        let dim = 5;
        let got: Vec<usize> = (0..dim)
            .flat_map(|i| (i + 1..dim).map(move |j| skew_index(i, j, dim)))
            .collect();
        let want: Vec<usize> = (dim * dim..dim * dim + dim * (dim - 1) / 2).collect();
        assert_eq!(got, want);
    }

    #[test]
    fn the_output_map_keeps_each_entry_where_it_is() {
        let m = output_map(2, 4, true);
        // J's (0,0), (0,1), (1,0), (1,1), then skew (0,1).
        assert_eq!(m, vec![0, 1, 4, 5, 16]);
    }
}
