//! The check that a twin's numbers are still numbers: run once per filter step on the true
//! pose, the filter's mean and the diagonal of its covariance.
//!
//! A value out of floating-point range shows there first: every prediction and update writes
//! the whole mean and the diagonal from the entries it reads, so a non-finite off-diagonal
//! entry reaches the diagonal within a step. The check reads `5 + 2·(5 + 3Ñ)` numbers, against
//! the `(5 + 3Ñ)²` the step's updates write, so it costs nothing measurable.

use super::ekf::Ekf;
use super::filter::row;
use super::orbit::POSE;

/// Names of the pose components, as the columns of `trajectory.csv` end.
const POSE_NAMES: [&str; POSE] = ["x", "y", "z", "phi", "theta"];

/// The first non-finite number found, named.
#[derive(Clone, Debug, PartialEq)]
pub struct NonFinite {
    /// What it is: `true_theta`, `est_x`, `the mean of landmark 3 (x)`, `P[7,7]` ...
    pub quantity: String,
    /// Its value (inf, -inf or NaN).
    pub value: f64,
}

impl std::fmt::Display for NonFinite {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} = {}", self.quantity, self.value)
    }
}

/// The state index `i` named: a pose component (`x` ... `theta`) or a landmark's coordinate
/// with the landmark's id.
fn state_name(ekf: &Ekf, i: usize) -> String {
    if i < POSE {
        return POSE_NAMES[i].to_string();
    }
    let slot = (i - POSE) / 3;
    let coordinate = ["x", "y", "z"][(i - POSE) % 3];
    match ekf.ids.get(slot) {
        Some(id) => format!("landmark {id} {coordinate}"),
        None => format!("state {i}"),
    }
}

/// The first non-finite value of the true pose `truth`, then of `ekf`'s mean, then of its
/// covariance's diagonal; `None` when they are all finite.
pub fn first_non_finite(truth: &[f64; POSE], ekf: &Ekf) -> Option<NonFinite> {
    if let Some(k) = truth.iter().position(|v| !v.is_finite()) {
        return Some(NonFinite {
            quantity: format!("the true pose's {} (true_{})", POSE_NAMES[k], POSE_NAMES[k]),
            value: truth[k],
        });
    }
    if let Some(i) = ekf.x.iter().position(|v| !v.is_finite()) {
        return Some(NonFinite {
            quantity: format!("the estimate's {}", state_name(ekf, i)),
            value: ekf.x[i],
        });
    }
    (0..ekf.dim()).find_map(|i| {
        let v = ekf.p[row(i) + i];
        (!v.is_finite()).then(|| NonFinite {
            quantity: format!(
                "the covariance's variance of {} (P[{i},{i}])",
                state_name(ekf, i)
            ),
            value: v,
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ekf() -> Ekf {
        Ekf::new([0.0, 29.2, 0.0, 0.0, 0.0], [0.01; POSE], 4)
    }

    /// Finite numbers pass; a non-finite value in the truth, the mean or the diagonal is found
    /// and named, the truth first.
    #[test]
    fn each_non_finite_place_is_found_and_named() {
        let truth = [0.0, 29.2, 0.0, 0.0, 0.0];
        let mut e = ekf();
        assert_eq!(first_non_finite(&truth, &e), None);
        let mut t = truth;
        t[4] = f64::INFINITY;
        let found = first_non_finite(&t, &e).expect("found");
        assert_eq!(
            found.to_string(),
            "the true pose's theta (true_theta) = inf"
        );
        e.x[1] = f64::NAN;
        assert!(first_non_finite(&t, &e)
            .unwrap()
            .quantity
            .contains("true_theta"));
        assert_eq!(
            first_non_finite(&truth, &e).unwrap().to_string(),
            "the estimate's y = NaN"
        );
        let mut e = ekf();
        e.p[row(3) + 3] = f64::NEG_INFINITY;
        assert_eq!(
            first_non_finite(&truth, &e).unwrap().to_string(),
            "the covariance's variance of phi (P[3,3]) = -inf"
        );
        // A landmark's coordinate is named with the landmark's id, not its slot.
        let mut e = ekf();
        e.ids.push(2);
        e.x.extend([1.0, f64::NAN, 0.0]);
        e.p.resize(crate::model::filter::packed_len(POSE + 3), 0.0);
        assert_eq!(
            first_non_finite(&truth, &e).unwrap().to_string(),
            "the estimate's landmark 2 y = NaN"
        );
        // An off-diagonal entry is not read (it reaches the diagonal by the next step).
        let mut e = ekf();
        e.p[row(3) + 1] = f64::NAN;
        assert_eq!(first_non_finite(&truth, &e), None);
    }
}
