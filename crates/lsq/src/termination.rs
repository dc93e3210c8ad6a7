//! Why the solver stopped, and the convergence tests that decide it.

/// Why the solver stopped.
///
/// Compare variants, not strings: `report.termination ==
/// TerminationReason::MaxEvaluations`. In JSON (serde) and `Display` each
/// variant is its SciPy-style short name ([`TerminationReason::as_str`]), so
/// diagnostics files keep their `"termination": "max_nfev"` form.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum TerminationReason {
    /// ‖g·v‖∞ < gtol (first-order optimality, SciPy status 1).
    #[serde(rename = "gtol")]
    GradientTolerance,
    /// Relative cost reduction below ftol (status 2).
    #[serde(rename = "ftol")]
    CostTolerance,
    /// Relative step below xtol (status 3).
    #[serde(rename = "xtol")]
    StepTolerance,
    /// Both ftol and xtol met (status 4).
    #[serde(rename = "ftol+xtol")]
    CostAndStepTolerance,
    /// The minimum is nearer than the solver's `precision` in standard
    /// errors (not a SciPy status: its solver has no such test).
    #[serde(rename = "precision")]
    Precision,
    /// The evaluation budget ran out before any tolerance was met (status 0).
    #[serde(rename = "max_nfev")]
    MaxEvaluations,
}

impl TerminationReason {
    /// Whether a convergence criterion (not the budget) ended the run.
    pub fn converged(self) -> bool {
        !matches!(self, TerminationReason::MaxEvaluations)
    }
    /// Short stable name used in JSON diagnostics.
    pub fn as_str(self) -> &'static str {
        match self {
            TerminationReason::GradientTolerance => "gtol",
            TerminationReason::CostTolerance => "ftol",
            TerminationReason::StepTolerance => "xtol",
            TerminationReason::CostAndStepTolerance => "ftol+xtol",
            TerminationReason::Precision => "precision",
            TerminationReason::MaxEvaluations => "max_nfev",
        }
    }
}

impl std::fmt::Display for TerminationReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The tolerance tests after an accepted or rejected step (SciPy
/// `check_termination`): the cost test needs a trustworthy model (ratio >
/// 0.25), the step test is relative to ‖x‖.
pub(crate) fn check_termination(
    d_cost: f64,
    cost: f64,
    dx_norm: f64,
    x_norm: f64,
    ratio: f64,
    ftol: f64,
    xtol: f64,
) -> Option<TerminationReason> {
    let f_ok = d_cost < ftol * cost && ratio > 0.25;
    let x_ok = dx_norm < xtol * (xtol + x_norm);
    match (f_ok, x_ok) {
        (true, true) => Some(TerminationReason::CostAndStepTolerance),
        (true, false) => Some(TerminationReason::CostTolerance),
        (false, true) => Some(TerminationReason::StepTolerance),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [TerminationReason; 6] = [
        TerminationReason::GradientTolerance,
        TerminationReason::CostTolerance,
        TerminationReason::StepTolerance,
        TerminationReason::CostAndStepTolerance,
        TerminationReason::Precision,
        TerminationReason::MaxEvaluations,
    ];

    /// Diagnostics JSON carries the SciPy short name, as before the enum
    /// was serialised directly: serde, Display and `as_str` agree.
    #[test]
    fn serde_and_display_use_the_scipy_short_names() {
        for t in ALL {
            let json = serde_json::to_string(&t).unwrap();
            assert_eq!(json, format!("\"{}\"", t.as_str()));
            assert_eq!(t.to_string(), t.as_str());
            let back: TerminationReason = serde_json::from_str(&json).unwrap();
            assert_eq!(back, t);
        }
    }

    /// Only the exhausted budget counts as not converged.
    #[test]
    fn only_the_budget_is_not_convergence() {
        for t in ALL {
            assert_eq!(t.converged(), t != TerminationReason::MaxEvaluations);
        }
    }

    /// ftol needs ratio > 0.25; xtol is relative to ‖x‖; both give the
    /// combined reason, neither gives none.
    #[test]
    fn tolerance_tests_pick_the_reason() {
        use TerminationReason::*;
        let ok = |d_cost, ratio, dx| check_termination(d_cost, 1.0, dx, 1.0, ratio, 1e-8, 1e-8);
        assert_eq!(ok(1e-9, 0.5, 1.0), Some(CostTolerance));
        assert_eq!(ok(1e-9, 0.2, 1.0), None);
        assert_eq!(ok(1.0, 0.5, 1e-9), Some(StepTolerance));
        assert_eq!(ok(1e-9, 0.5, 1e-9), Some(CostAndStepTolerance));
        assert_eq!(ok(1.0, 0.5, 1.0), None);
    }
}
