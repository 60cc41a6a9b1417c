//! The CSV tables the commands read (`x1..xD` states) and write.

use crate::data;
use anyhow::{bail, Result};
use std::path::Path;

/// Writes a CSV with `header` and `rows`, whole or not at all.
pub fn write_csv(
    path: &Path,
    header: &[String],
    rows: impl Iterator<Item = Vec<String>>,
) -> Result<()> {
    let mut s = header.join(",");
    s.push('\n');
    for r in rows {
        s.push_str(&r.join(","));
        s.push('\n');
    }
    Ok(ncds_output::write_atomic(path, s.as_bytes())?)
}

/// Reads an `x1..xD` CSV and checks it has the model's `d` columns.
pub fn read_states(path: &Path, d: usize) -> Result<Vec<Vec<f64>>> {
    let (_, rows) = data::read_points_csv(path, None)?;
    if rows[0].len() != d {
        bail!(
            "{}: {} state columns, the model has D = {d}",
            path.display(),
            rows[0].len()
        );
    }
    Ok(rows)
}

/// Reads an `x,y,z,qw,qx,qy,qz` CSV (poses; every quaternion checked,
/// errors naming the line).
pub fn read_poses(path: &Path) -> Result<Vec<Vec<f64>>> {
    let (_, rows, pose) = data::read_csv_columns(path, None)?;
    if !pose {
        bail!(
            "{}: a pose model reads poses, header `{}`",
            path.display(),
            crate::pose_data::POSE_COLUMNS.join(",")
        );
    }
    Ok(rows)
}

/// A number as the tables print it: the shortest text that reads back to
/// the same value.
pub fn number(v: f64) -> String {
    format!("{v}")
}

/// `x1..xD` column names, or with another `prefix`.
pub fn columns(prefix: &str, d: usize) -> impl Iterator<Item = String> + '_ {
    (1..=d).map(move |k| format!("{prefix}{k}"))
}
