//! Lengths in the data's unit as the commands print them: as many decimals
//! as the data's scale needs, so that a set in metres or radians shows the
//! digits a set in millimetres does.

/// Past this many added decimals (a scale below 1e-5 units) lengths are
/// printed in scientific notation, with the figure's own decimals.
const MAX_EXTRA_DECIMALS: usize = 6;

/// From this scale up lengths are printed in scientific notation too: a
/// fixed-point figure would run to dozens of digits (a set at 1e30 units).
const MIN_SCIENTIFIC_SCALE: f64 = 1e6;

/// How the commands print lengths of one data set.
#[derive(Clone, Debug)]
pub struct Lengths {
    /// ` mm` for a named unit, empty for unitless coordinates.
    suffix: String,
    /// Decimals added to each figure's own: 0 at a scale of 10 units or
    /// more, one more per decade below.
    extra: usize,
    /// Figures in scientific notation: a scale below 1e-5 units or from
    /// 1e6 up.
    scientific: bool,
}

impl Lengths {
    /// For data in `unit` (empty: unitless) whose largest coordinate
    /// deviation from the target is `scale`.
    pub fn new(unit: &str, scale: f64) -> Self {
        let extra = if scale.is_finite() && scale > 0.0 {
            (1.0 - scale.log10().floor()).clamp(0.0, 15.0) as usize
        } else {
            0
        };
        Self {
            suffix: unit_suffix(unit),
            extra,
            scientific: extra > MAX_EXTRA_DECIMALS || scale >= MIN_SCIENTIFIC_SCALE,
        }
    }

    /// For the set `ds`: its unit, at its scale ([`crate::ood::data_scale`]).
    pub fn of(ds: &crate::data::Dataset) -> Self {
        Self::new(&ds.unit, crate::ood::data_scale(ds))
    }

    /// `v` with `decimals` decimals (at a scale of 10 units; more below,
    /// scientific below 1e-5 units and from 1e6 up) and no unit.
    pub fn num(&self, v: impl Into<f64>, decimals: usize) -> String {
        if self.scientific() {
            return format!("{:.*e}", decimals, v.into());
        }
        format!("{:.*}", decimals + self.extra, v.into())
    }

    /// `v` as [`Lengths::num`] prints it, then the unit.
    pub fn len(&self, v: impl Into<f64>, decimals: usize) -> String {
        format!("{}{}", self.num(v, decimals), self.suffix)
    }

    /// Whether figures are printed in scientific notation (a scale below
    /// 1e-5 units or from 1e6 up).
    pub fn scientific(&self) -> bool {
        self.scientific
    }

    /// ` mm`, or nothing for unitless data.
    pub fn suffix(&self) -> &str {
        &self.suffix
    }
}

/// ` mm` after a figure in `unit`, nothing for unitless data.
pub fn unit_suffix(unit: &str) -> String {
    if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    }
}

#[cfg(test)]
mod tests {
    use super::Lengths;

    #[test]
    fn millimetre_sets_keep_their_digits_and_finer_units_gain_some() {
        // LASA: a scale of tens of millimetres.
        assert_eq!(Lengths::new("mm", 42.0).len(2.5161, 3), "2.516 mm");
        assert_eq!(Lengths::new("mm", 10.0).len(2.5161, 3), "2.516 mm");
        // The same motion in metres and in radians-sized joint data.
        assert_eq!(Lengths::new("m", 0.042).len(0.0025161, 3), "0.002516 m");
        assert_eq!(Lengths::new("rad", 1.2).num(0.04521, 3), "0.0452");
        assert_eq!(Lengths::new("m", 4.2e-5).len(2.5161e-6, 3), "0.000002516 m");
        assert_eq!(Lengths::new("", 4.2e-11).len(2.5161e-12, 3), "2.516e-12");
        assert!(Lengths::new("", 4.2e-11).scientific() && !Lengths::new("m", 4.2e-5).scientific());
        // Huge scales go scientific too; below 1e6 they stay fixed-point.
        assert_eq!(Lengths::new("", 4.9e29).len(4.9486e28, 3), "4.949e28");
        assert_eq!(Lengths::new("mm", 9.9e5).len(12345.678, 3), "12345.678 mm");
        assert!(Lengths::new("", 1e6).scientific());
        // No spread (a constant demo): the figure's own decimals.
        assert_eq!(Lengths::new("", 0.0).len(0.0, 3), "0.000");
        assert_eq!(Lengths::new("mm", f64::NAN).suffix(), " mm");
    }
}
