//! The obstacles CSV that `rollout`, `eval` and `plot` take with
//! `--obstacles FILE`: a header and one obstacle per row, columns `x1..xD`
//! (centre), `r1..rD` (semi-axes; equal for a sphere), `margin` (added to
//! every semi-axis), and optionally `v1..vD` (velocity, data units per
//! second) and the rotation about the centre: `yaw_deg` (D = 2) or the unit
//! quaternion `qw,qx,qy,qz` (D = 3). Columns may come in any order; every
//! one of a group must be there, no other is allowed, and a bad row is an
//! error naming its line.

use anyhow::{bail, Context, Result};
use ncds_embedded::obstacle::{Obstacle, ObstacleSet, Rotation, MAX_OBSTACLES, MAX_OBSTACLE_DIM};
use std::collections::HashMap;
use std::path::Path;

/// Reads an obstacles CSV for a model of dimension `dim`.
pub fn read_obstacles(path: &Path, dim: usize) -> Result<ObstacleSet> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot open", path.display()))?;
    parse_obstacles(&bytes, &path.display().to_string(), dim)
}

/// [`read_obstacles`] on the bytes of a file called `name` (for errors).
pub fn parse_obstacles(bytes: &[u8], name: &str, dim: usize) -> Result<ObstacleSet> {
    if dim > MAX_OBSTACLE_DIM {
        bail!("{name}: obstacles are at most {MAX_OBSTACLE_DIM}-D (a position or joint space); the model has D = {dim}");
    }
    let (mut rdr, headers) = crate::data::csv_reader(bytes, name)?;
    let mut at: HashMap<&str, usize> = HashMap::new();
    for (j, h) in headers.iter().enumerate() {
        if at.insert(h.as_str(), j).is_some() {
            bail!("{name}: line 1: column `{h}` appears twice");
        }
    }
    let group =
        |prefix: &str| -> Vec<String> { (1..=dim).map(|k| format!("{prefix}{k}")).collect() };
    let (centre, axes, velocity) = (group("x"), group("r"), group("v"));
    let mut known: Vec<&str> = centre.iter().chain(&axes).map(String::as_str).collect();
    known.push("margin");
    for h in &known {
        if !at.contains_key(h) {
            bail!(
                "{name}: line 1: missing column `{h}` (an obstacle of the model's D = {dim} needs `{}`, `{}`, `margin`, optionally `{}` and `yaw_deg` (2-D) or `qw,qx,qy,qz` (3-D))",
                centre.join(","),
                axes.join(","),
                velocity.join(",")
            );
        }
    }
    let has_velocity = velocity.iter().any(|v| at.contains_key(v.as_str()));
    if has_velocity {
        if let Some(v) = velocity.iter().find(|v| !at.contains_key(v.as_str())) {
            bail!(
                "{name}: line 1: missing column `{v}` (velocity columns come as `{}`)",
                velocity.join(",")
            );
        }
        known.extend(velocity.iter().map(String::as_str));
    }
    let has_yaw = at.contains_key("yaw_deg");
    if has_yaw {
        if dim != 2 {
            bail!("{name}: line 1: `yaw_deg` is only defined for 2-D obstacles (the model has D = {dim})");
        }
        known.push("yaw_deg");
    }
    const QUATERNION: [&str; 4] = ["qw", "qx", "qy", "qz"];
    let has_quaternion = QUATERNION.iter().any(|q| at.contains_key(q));
    if has_quaternion {
        if dim != 3 {
            bail!("{name}: line 1: the rotation `qw,qx,qy,qz` is only defined for 3-D obstacles (the model's are {dim}-D)");
        }
        if let Some(q) = QUATERNION.iter().find(|q| !at.contains_key(*q)) {
            bail!("{name}: line 1: missing column `{q}` (a rotation comes as `qw,qx,qy,qz`)");
        }
        known.extend(QUATERNION);
    }
    if let Some(h) = headers.iter().find(|h| !known.contains(&h.as_str())) {
        bail!(
            "{name}: line 1: unknown column `{h}` for a D = {dim} model (columns: `{}`, `{}`, `margin`, optionally `{}`, `yaw_deg` (2-D) or `qw,qx,qy,qz` (3-D))",
            centre.join(","),
            axes.join(","),
            velocity.join(",")
        );
    }
    let mut set = ObstacleSet::new();
    let mut at_line = crate::data::LineCounter::new(bytes);
    let mut rec = csv::StringRecord::new();
    while let Some(line) = at_line.read(&mut rdr, &mut rec, name)? {
        let num = |col: &str| -> Result<f32> {
            let text = rec.get(at[col]).unwrap_or("");
            let v: f32 = text.parse().with_context(|| {
                format!("{name}: line {line}, column `{col}`: `{text}` is not a number")
            })?;
            if !v.is_finite() {
                bail!("{name}: line {line}, column `{col}`: `{text}` is not finite");
            }
            Ok(v)
        };
        let c: Vec<f32> = centre.iter().map(|h| num(h)).collect::<Result<_>>()?;
        let r: Vec<f32> = axes.iter().map(|h| num(h)).collect::<Result<_>>()?;
        if let Some(k) = r.iter().position(|&a| a <= 0.0) {
            bail!(
                "{name}: line {line}, column `{}`: a semi-axis must be positive, found {}",
                axes[k],
                r[k]
            );
        }
        let margin = num("margin")?;
        if margin < 0.0 {
            bail!("{name}: line {line}, column `margin`: must be >= 0, found {margin}");
        }
        let v: Vec<f32> = if has_velocity {
            velocity.iter().map(|h| num(h)).collect::<Result<_>>()?
        } else {
            vec![0.0; dim]
        };
        let rotation = if has_yaw {
            Rotation::Yaw(num("yaw_deg")?.to_radians())
        } else if has_quaternion {
            let q = [num("qw")?, num("qx")?, num("qy")?, num("qz")?];
            let n = q.iter().map(|c| c * c).sum::<f32>().sqrt();
            if (n - 1.0).abs() > 0.01 {
                bail!("{name}: line {line}: the quaternion `qw,qx,qy,qz` has norm {n}, not within 0.01 of 1");
            }
            Rotation::Quaternion(q)
        } else {
            Rotation::None
        };
        let o = Obstacle::rotated(&c, &r, margin, &v, rotation)
            .map_err(|e| anyhow::anyhow!("{name}: line {line}: {e}"))?;
        if set.len() == MAX_OBSTACLES {
            bail!("{name}: line {line}: more than {MAX_OBSTACLES} obstacles (the controller's table holds {MAX_OBSTACLES})");
        }
        set.push(o)
            .map_err(|e| anyhow::anyhow!("{name}: line {line}: {e}"))?;
    }
    if set.is_empty() {
        bail!("{name}: no obstacle rows after the header");
    }
    Ok(set)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(csv: &str, dim: usize) -> String {
        format!(
            "{:#}",
            parse_obstacles(csv.as_bytes(), "obs.csv", dim).unwrap_err()
        )
    }

    #[test]
    fn reads_spheres_ellipses_velocities_and_yaw_in_any_column_order() {
        let s = parse_obstacles(
            b"margin,x1,x2,r1,r2,yaw_deg,v1,v2\n2,-10,5,8,4,90,1,0\n0,3,3,1,1,0,0,-2\n",
            "obs.csv",
            2,
        )
        .unwrap();
        assert_eq!(s.len(), 2);
        let (_, o) = s.iter().next().unwrap();
        assert_eq!(o.center(), &[-10.0, 5.0]);
        assert_eq!(o.axes_with_margin(), &[10.0, 6.0]);
        assert_eq!(o.velocity(), &[1.0, 0.0]);
        assert!((o.yaw() - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        let s3 =
            parse_obstacles(b"x1,x2,x3,r1,r2,r3,margin\n0,0,0,1,1,1,0.5\n", "obs.csv", 3).unwrap();
        assert_eq!(s3.iter().next().unwrap().1.dim(), 3);
    }

    #[test]
    fn bad_files_name_the_line_and_column() {
        assert!(err("x1,x2,r1,margin\n0,0,1,0\n", 2).contains("missing column `r2`"));
        assert!(err("x1,x2,r1,r2,margin,v1\n0,0,1,1,0,1\n", 2).contains("missing column `v2`"));
        assert!(
            err("x1,x2,r1,r2,margin,colour\n0,0,1,1,0,1\n", 2).contains("unknown column `colour`")
        );
        assert!(
            err("x1,x2,x3,r1,r2,r3,margin,yaw_deg\n0,0,0,1,1,1,0,0\n", 3)
                .contains("only defined for 2-D")
        );
        assert!(err("x1,x2,r1,r2,margin\n0,0,1,1,0\n0,abc,1,1,0\n", 2)
            .contains("line 3, column `x2`: `abc`"));
        // The file's own line, blank lines counted.
        assert!(err("x1,x2,r1,r2,margin\n\n0,0,1,1,0\n\n0,abc,1,1,0\n", 2)
            .contains("line 5, column `x2`: `abc`"));
        assert!(err("x1,x2,r1,r2,margin\n0,0,1,0,0\n", 2)
            .contains("line 2, column `r2`: a semi-axis must be positive"));
        assert!(err("x1,x2,r1,r2,margin\n0,0,1,1,-1\n", 2).contains("line 2, column `margin`"));
        assert!(err("x1,x2,r1,r2,margin\n0,inf,1,1,0\n", 2).contains("not finite"));
        assert!(err("x1,x2,r1,r2,margin\n", 2).contains("no obstacle rows"));
        assert!(err("x1,x2,r1,r2,margin\n0,0,1\n", 2).contains("line 2"));
        let many: String =
            "x1,x2,r1,r2,margin\n".to_string() + &"0,0,1,1,0\n".repeat(MAX_OBSTACLES + 1);
        assert!(err(&many, 2).contains(&format!(
            "line {}: more than {MAX_OBSTACLES}",
            MAX_OBSTACLES + 2
        )));
        assert!(err("x1,x1,r1,r2,margin\n0,0,1,1,0\n", 2).contains("appears twice"));
        assert!(err("x1\n0\n", 44).contains("at most 20-D"));
        assert!(
            err("x1,x2,r1,r2,margin,qw,qx,qy,qz\n0,0,1,1,0,1,0,0,0\n", 2)
                .contains("only defined for 3-D")
        );
        assert!(err(
            "x1,x2,x3,r1,r2,r3,margin,qw,qx,qy\n0,0,0,1,1,1,0,1,0,0\n",
            3
        )
        .contains("missing column `qz`"));
        assert!(err(
            "x1,x2,x3,r1,r2,r3,margin,qw,qx,qy,qz\n0,0,0,1,1,1,0,1,0,0,0\n0,0,0,1,1,1,0,2,0,0,0\n",
            3
        )
        .contains("line 3: the quaternion"));
    }
}
