//! From a trained network to its blob: the header a dataset implies and the
//! weights rounded to `f32`.

use super::Trained;
use crate::data::Dataset;
use crate::spec::ModelSpec;
use ncds_embedded::blob::Header;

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
    h.pose = ds.pose;
    h.meta.source =
        heapless::String::try_from(&ds.source[..ds.source.len().min(64)]).unwrap_or_default();
    h
}

impl Trained {
    /// The blob bytes: header plus the parameters rounded to `f32`.
    pub fn to_blob(&self) -> Vec<u8> {
        let w: Vec<f32> = self.params.iter().map(|&x| x as f32).collect();
        ncds_embedded::blob::encode(self.net.header.clone(), &w).expect("header encodes")
    }
}
