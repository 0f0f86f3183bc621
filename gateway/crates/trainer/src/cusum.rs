//! The learning curve's CUSUM (Kestin 1995; Bolsin and Colson 2000): a pure function over a
//! trainee's attempts, oldest first, each a success or a failure. No I/O, no clock.
//!
//! With `P = ln(p1/p0)`, `Q = ln((1-p0)/(1-p1))`: `s = Q/(P+Q)`, `a = ln((1-beta)/alpha)`,
//! `b = ln((1-alpha)/beta)`, `h0 = b/(P+Q)`, `h1 = a/(P+Q)`. The sum starts at 0, adds `1 - s`
//! for a failure and `-s` for a success; the trainee is competent (failure rate p0, acceptable)
//! at the first attempt where it reaches `-h0` or below, and unacceptable (p1) at the first where
//! it reaches `+h1` or above. `docs/review.md` is the contract.

use serde::Serialize;

/// The chart's parameters: acceptable and unacceptable failure rates, and the two error rates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CusumParams {
    /// The acceptable failure rate.
    pub p0: f64,
    /// The unacceptable failure rate.
    pub p1: f64,
    /// The chance of calling a trainee at p0 unacceptable (type I).
    pub alpha: f64,
    /// The chance of calling a trainee at p1 competent (type II).
    pub beta: f64,
}

impl Default for CusumParams {
    /// The contract's defaults: p0 0.2, p1 0.35, alpha 0.05, beta 0.2.
    fn default() -> Self {
        Self {
            p0: 0.2,
            p1: 0.35,
            alpha: 0.05,
            beta: 0.2,
        }
    }
}

/// Parameters that do not make a chart.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CusumError {
    /// The failure rates are not `0 < p0 < p1 < 1`.
    #[error("the failure rates must satisfy 0 < p0 < p1 < 1 (p0 {p0}, p1 {p1})")]
    Rates {
        /// The acceptable rate given.
        p0: f64,
        /// The unacceptable rate given.
        p1: f64,
    },
    /// An error rate is not strictly between 0 and 0.5.
    #[error("{name} must be above 0 and below 0.5 (got {value})")]
    ErrorRate {
        /// `alpha` or `beta`.
        name: &'static str,
        /// The value given.
        value: f64,
    },
}

/// The chart: its constants, the sum after each attempt and the first crossings.
#[derive(Debug, Clone, PartialEq, Serialize, ts_rs::TS)]
pub struct Cusum {
    /// The acceptable failure rate.
    pub p0: f64,
    /// The unacceptable failure rate.
    pub p1: f64,
    /// Type I error rate.
    pub alpha: f64,
    /// Type II error rate.
    pub beta: f64,
    /// What a success takes off the sum (a failure adds `1 - s`).
    pub s: f64,
    /// The lower decision line is `-h0`.
    pub h0: f64,
    /// The upper decision line is `+h1`.
    pub h1: f64,
    /// The sum after each attempt.
    pub values: Vec<f64>,
    /// The 1-based attempt at which the sum first reached `-h0` or below.
    pub competent_at: Option<usize>,
    /// The 1-based attempt at which the sum first reached `+h1` or above.
    pub unacceptable_at: Option<usize>,
}

impl CusumParams {
    /// Checks `0 < p0 < p1 < 1` and `0 < alpha, beta < 0.5` (NaN fails every check).
    pub fn check(&self) -> Result<(), CusumError> {
        let Self {
            p0,
            p1,
            alpha,
            beta,
        } = *self;
        if !(0.0 < p0 && p0 < p1 && p1 < 1.0) {
            return Err(CusumError::Rates { p0, p1 });
        }
        for (name, value) in [("alpha", alpha), ("beta", beta)] {
            if !(0.0 < value && value < 0.5) {
                return Err(CusumError::ErrorRate { name, value });
            }
        }
        Ok(())
    }
}

/// The chart of `successes` (oldest first; `false` is a failure) under `params`.
pub fn cusum(params: CusumParams, successes: &[bool]) -> Result<Cusum, CusumError> {
    params.check()?;
    let CusumParams {
        p0,
        p1,
        alpha,
        beta,
    } = params;
    let p = (p1 / p0).ln();
    let q = ((1.0 - p0) / (1.0 - p1)).ln();
    let s = q / (p + q);
    let a = ((1.0 - beta) / alpha).ln();
    let b = ((1.0 - alpha) / beta).ln();
    let h0 = b / (p + q);
    let h1 = a / (p + q);
    let mut sum = 0.0;
    let mut values = Vec::with_capacity(successes.len());
    let (mut competent_at, mut unacceptable_at) = (None, None);
    for (i, &success) in successes.iter().enumerate() {
        sum += if success { -s } else { 1.0 - s };
        values.push(sum);
        if competent_at.is_none() && sum <= -h0 {
            competent_at = Some(i + 1);
        }
        if unacceptable_at.is_none() && sum >= h1 {
            unacceptable_at = Some(i + 1);
        }
    }
    Ok(Cusum {
        p0,
        p1,
        alpha,
        beta,
        s,
        h0,
        h1,
        values,
        competent_at,
        unacceptable_at,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    // The worked example, by hand (natural logarithms):
    //   P = ln(0.35 / 0.2) = ln 1.75 = 0.559615787935423
    //   Q = ln(0.8 / 0.65) = ln 1.230769... = 0.207639364778245
    //   P + Q = 0.767255152713667
    //   s = Q / (P + Q) = 0.270626223941091, so a failure adds 1 - s = 0.729373776058909
    //   a = ln(0.8 / 0.05) = ln 16 = 2.772588722239781
    //   b = ln(0.95 / 0.2) = ln 4.75 = 1.558144618046549
    //   h0 = b / (P + Q) = 2.030803719643491
    //   h1 = a / (P + Q) = 3.613646271952099
    const S: f64 = 0.270_626_223_941_090_6;
    const H0: f64 = 2.030_803_719_643_490_7;
    const H1: f64 = 3.613_646_271_952_098_8;

    fn outcomes(text: &str) -> Vec<bool> {
        text.chars().map(|c| c == 'S').collect()
    }

    #[test]
    fn the_constants_of_the_worked_example() {
        let c = cusum(CusumParams::default(), &[]).unwrap();
        assert!((c.s - S).abs() < 1e-9, "{}", c.s);
        assert!((c.h0 - H0).abs() < 1e-9, "{}", c.h0);
        assert!((c.h1 - H1).abs() < 1e-9, "{}", c.h1);
        assert!(c.values.is_empty() && c.competent_at.is_none() && c.unacceptable_at.is_none());
    }

    #[test]
    fn a_failure_then_successes_crosses_the_lower_line_at_attempt_12() {
        // F: 0.729374. Then each S takes 0.270626 off:
        // after 10 S (attempt 11): 0.729374 - 2.706262 = -1.976889 > -2.030804, not yet;
        // after 11 S (attempt 12): -2.247515 <= -2.030804: competent at 12.
        let c = cusum(CusumParams::default(), &outcomes("FSSSSSSSSSSSS")).unwrap();
        assert!((c.values[0] - (1.0 - S)).abs() < 1e-9);
        assert!((c.values[10] - (1.0 - 11.0 * S)).abs() < 1e-9);
        assert!(c.values[10] > -H0);
        assert!((c.values[11] - (1.0 - 12.0 * S)).abs() < 1e-9);
        assert_eq!(c.competent_at, Some(12));
        assert_eq!(c.unacceptable_at, None);
        assert_eq!(c.values.len(), 13);
    }

    #[test]
    fn repeated_failures_cross_the_upper_line_at_attempt_7() {
        // F F S F F F F: 0.729374, 1.458748, 1.188121, 1.917495, 2.646869, 3.376243 (< 3.613646),
        // 4.105616 (>= 3.613646): unacceptable at 7.
        let c = cusum(CusumParams::default(), &outcomes("FFSFFFF")).unwrap();
        let want = [
            0.729_373_776,
            1.458_747_552,
            1.188_121_328,
            1.917_495_104,
            2.646_868_880,
            3.376_242_657,
            4.105_616_433,
        ];
        for (got, want) in c.values.iter().zip(want) {
            assert!((got - want).abs() < 1e-8, "{got} {want}");
        }
        assert_eq!(c.unacceptable_at, Some(7));
        assert_eq!(c.competent_at, None);
    }

    #[test]
    fn parameters_out_of_range_are_refused() {
        let bad = |p0, p1, alpha, beta| {
            cusum(
                CusumParams {
                    p0,
                    p1,
                    alpha,
                    beta,
                },
                &[true],
            )
            .unwrap_err()
        };
        assert!(matches!(
            bad(0.35, 0.2, 0.05, 0.2),
            CusumError::Rates { .. }
        ));
        assert!(matches!(bad(0.0, 0.2, 0.05, 0.2), CusumError::Rates { .. }));
        assert!(matches!(bad(0.2, 1.0, 0.05, 0.2), CusumError::Rates { .. }));
        assert!(matches!(
            bad(f64::NAN, 0.3, 0.05, 0.2),
            CusumError::Rates { .. }
        ));
        assert_eq!(
            bad(0.2, 0.35, 0.5, 0.2).to_string(),
            "alpha must be above 0 and below 0.5 (got 0.5)"
        );
        assert!(matches!(
            bad(0.2, 0.35, 0.05, 0.0),
            CusumError::ErrorRate { name: "beta", .. }
        ));
    }
}
