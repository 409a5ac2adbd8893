//! What a recording can tell about each candidate: found, not needed, or not
//! identifiable — with the estimate a candidate trades off against, the
//! correlation, and the experiment (from its row in [`super::candidates`])
//! that would tell them apart.

use super::fit::ModelFit;
use super::{candidates, select};
use crate::plant::EffectKind;
use serde::Serialize;

/// What the analysis can say about one candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum VerdictKind {
    /// Named: it is in the improved model.
    Found,
    /// The recording pins it down, and there is no residual it explains.
    NotNeeded,
    /// The recording cannot tell: its parameter trades off against another
    /// one, or sits at the edge of its range; a different excitation could.
    NotIdentifiable,
}

/// One candidate's verdict, with its evidence and, when the recording cannot
/// tell, the experiment that could.
#[derive(Debug, Clone, Serialize)]
pub struct Verdict {
    pub effect: EffectKind,
    pub verdict: VerdictKind,
    pub detail: String,
    /// The parameter it trades off against most, and the correlation.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub correlated_with: Option<(String, f64)>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub experiment: Option<&'static str>,
}

/// A correlation beyond which two estimates are one direction the data cannot split.
const UNIDENTIFIABLE_CORRELATION: f64 = 0.95;

/// The same for a candidate that explains a real residual (more than the
/// explained-error gate asks) and was still not kept: its estimate shares over
/// 80 % of its variance with another (variance inflation > 5). That is a term
/// the recording cannot tell from the other, not one it does not need (all
/// eight seed 2: the lag explains 0.127 °C, 2.4× the noise, with its time
/// constant at −0.92 against the delay).
const TRADED_WHILE_EXPLAINING_CORRELATION: f64 = 0.9;

/// The verdict on `effect`, from its fit on top of the final model (`None`: not tried, the model was at the noise).
pub(crate) fn verdict(
    effect: EffectKind,
    base: &ModelFit,
    fit: Option<&ModelFit>,
    noise_c: f64,
) -> Verdict {
    let c = candidates::candidate(effect);
    let Some(fit) = fit else {
        return Verdict {
            effect,
            verdict: VerdictKind::NotNeeded,
            detail:
                "not tried: the improved model already explains the recording down to its noise"
                    .into(),
            correlated_with: None,
            experiment: None,
        };
    };
    let explained_c = (base.holdout_rmse_c.powi(2) - fit.holdout_rmse_c.powi(2))
        .max(0.0)
        .sqrt();
    // The effect's strongest correlation with any other estimate.
    let mut worst: Option<(String, f64)> = None;
    if let Some(range) = fit.space.range_of(effect) {
        for i in range.clone() {
            // Every other estimate, the experiments' room offsets (after the
            // parameters in θ) included: an effect can trade off against a room.
            for j in 0..fit.theta.len() {
                if range.contains(&j) {
                    continue;
                }
                let r = fit
                    .correlation
                    .get(i)
                    .and_then(|row| row.get(j))
                    .copied()
                    .unwrap_or(f64::NAN);
                if r.is_finite() && worst.as_ref().is_none_or(|(_, w)| r.abs() > w.abs()) {
                    let other = match fit.space.params.get(j) {
                        Some(p) => {
                            format!("{} ({})", p.name, p.effect.map_or("nominal", |e| e.name()))
                        }
                        None => {
                            format!("the room of experiment {}", j + 1 - fit.space.params.len())
                        }
                    };
                    worst = Some((format!("{other} against {}", fit.space.params[i].name), r));
                }
            }
        }
    }
    let pinned = select::pinned_parameter(fit, effect);
    let params: Vec<String> = fit
        .space
        .params_of(Some(effect), &fit.theta, &fit.std_theta)
        .iter()
        .map(|(n, v, s)| {
            if s.is_finite() && *s <= 100.0 * v.abs().max(1.0) {
                format!("{n} = {v:.4} ± {s:.2}")
            } else {
                format!("{n} = {v:.4} (undetermined)")
            }
        })
        .collect();
    let explains = select::explains_a_real_residual(explained_c, noise_c);
    let traded = worst.as_ref().filter(|(_, r)| {
        r.abs() > UNIDENTIFIABLE_CORRELATION
            || (explains && r.abs() > TRADED_WHILE_EXPLAINING_CORRELATION)
    });
    // A term pinned at the edge while explaining nothing at all has collapsed onto
    // "absent" (e.g. an enclosure so large and so coupled that it is the room).
    let collapsed = pinned.is_some() && traded.is_none() && explained_c < 0.1 * noise_c;
    if (pinned.is_some() && !collapsed) || traded.is_some() {
        let why = match (&pinned, traded) {
            (Some(p), _) => p.clone(),
            (None, Some((what, r))) => format!("{what}: correlation {r:+.2}"),
            (None, None) => String::new(),
        };
        return Verdict {
            effect,
            verdict: VerdictKind::NotIdentifiable,
            detail: format!(
                "not identifiable from this recording: {why} (fitted {}; it would explain {explained_c:.3} °C of the held-out error)",
                params.join(", ")
            ),
            correlated_with: worst,
            experiment: Some(c.experiment),
        };
    }
    Verdict {
        effect,
        verdict: VerdictKind::NotNeeded,
        detail: format!(
            "not needed: fitted on top of the final model ({}), it explains {explained_c:.3} °C of the held-out error{}",
            params.join(", "),
            if explained_c < noise_c {
                format!(", below the {noise_c:.3} °C noise")
            } else {
                ", too little to pass the gates".to_owned()
            }
        ),
        correlated_with: worst,
        experiment: None,
    }
}
