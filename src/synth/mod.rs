//! `smagrip synth`: recordings from a plant with concealed physics.
//!
//! The proof of the mismatch tool (`smagrip sysid`) is that it finds physics
//! it was not told about. This module makes such data: a [`TruthPlant`] with
//! chosen hidden effects (each with a law of its own, see [`truth`]) driven by
//! an excitation a lab would run on a real gripper — open-loop duty steps and
//! fan pulses alternating with closed-loop PID setpoint tracking across the
//! 35–70 °C range — recorded at the control period through the thermistor/ADC
//! chain with noise, in the canonical CSV. The answer key (every hidden
//! parameter) is returned beside it and written as `FILE.truth.json` by the
//! CLI, so tests and `docs/sysid.md` can compare what was recovered.

pub mod backend;
pub mod truth;

pub use backend::{TruthBackend, truth_backend};
pub use truth::{TruthPlant, TruthSpec};

use crate::actions::Action;
use crate::control::{ControllerKind, ControllerSettings, ObservationBuilder, build_baseline};
use crate::experiment::{Directive, Experiment};
use crate::plant::EffectKind;
use crate::recording::{Recording, RecordingRow};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What to generate.
#[derive(Debug, Clone)]
pub struct SynthConfig {
    pub effects: Vec<EffectKind>,
    /// Draws the hidden parameters (the plant).
    pub seed: u64,
    /// Draws the excitation and the noise (the session); the plant stays the same.
    pub session: u64,
    pub minutes: f64,
    pub period_s: f64,
    /// The hidden chamber (if `enclosure_heating` is hidden) is ventilated by the fan.
    pub ventilated_chamber: bool,
    /// Drive the plant with this experiment instead of the random excitation
    /// (`minutes` is then the experiment's length): what `smagrip excite`
    /// proposes, run on the concealed plant.
    pub experiment: Option<Experiment>,
    /// This session's room is this much warmer than the plant's draw, °C
    /// (the same gripper on another day).
    pub room_offset_c: f64,
    /// Hidden effects drawn in the form sysid fits, not the generator's law
    /// ([`TruthSpec::in_candidate_form`]; `synth --candidate-forms`).
    pub candidate_forms: Vec<EffectKind>,
    /// The thermistor electronics' slow wander is left out (`synth --without-wander`):
    /// a diagnostic, like `candidate_forms`.
    pub without_wander: bool,
}

impl SynthConfig {
    /// Seeds the session's plant (its noise, wander and jitter) and excitation.
    pub fn session_seed(&self) -> u64 {
        self.seed.wrapping_mul(1_000_003).wrapping_add(self.session)
    }

    pub fn new(effects: Vec<EffectKind>, seed: u64, minutes: f64) -> SynthConfig {
        SynthConfig {
            effects,
            seed,
            session: 0,
            minutes,
            period_s: 0.5,
            ventilated_chamber: false,
            experiment: None,
            room_offset_c: 0.0,
            candidate_forms: Vec::new(),
            without_wander: false,
        }
    }
}

/// One segment of the excitation.
#[derive(Debug, Clone, Copy)]
enum Segment {
    /// Open loop: hold an action for a while.
    Hold { action: Action, until_s: f64 },
    /// Closed loop: PID to a setpoint until a time.
    Track { setpoint_c: f64, until_s: f64 },
}

/// Above this the excitation switches to a fan-cooling hold (a lab would not cook the spring).
const EXCITATION_CEILING_C: f64 = crate::experiment::DEFAULT_CEILING_C;

/// Record one session of the concealed-effect plant.
pub fn generate(cfg: &SynthConfig) -> (Recording, TruthSpec) {
    let mut spec = TruthSpec::draw(&cfg.effects, cfg.seed);
    spec.base.environment.ambient_c += cfg.room_offset_c;
    spec.in_candidate_form(&cfg.candidate_forms);
    if cfg.without_wander {
        spec.electronics_wander_step_c = 0.0;
    }
    if let Some(e) = spec.hidden.enclosure_heating.as_mut() {
        e.ventilated = cfg.ventilated_chamber;
    }
    let session_seed = cfg.session_seed();
    let mut plant = TruthPlant::new(spec.clone(), session_seed);
    let mut rng = ChaCha8Rng::seed_from_u64(session_seed ^ 0xE7C1_7A71);
    let duration_s = cfg
        .experiment
        .as_ref()
        .map_or(cfg.minutes * 60.0, Experiment::duration_s);
    let next_segment = |rng: &mut ChaCha8Rng, t_s: f64| match &cfg.experiment {
        Some(e) => scheduled_segment(e, t_s),
        None => random_segment(rng, t_s, duration_s),
    };
    // A scheduled experiment's own ceiling (the daemon caps its holds there).
    let ceiling_c = cfg.experiment.as_ref().map_or(EXCITATION_CEILING_C, |e| {
        e.ceiling_under(crate::safety::SafetyConfig::default().max_temp_c)
    });
    let ticks = (duration_s / cfg.period_s).round() as usize;
    let mut pid = build_baseline(ControllerKind::Pid, &ControllerSettings::default());
    let mut observer = ObservationBuilder::new();
    let mut rows = Vec::with_capacity(ticks);
    let mut segment = next_segment(&mut rng, 0.0);
    for k in 0..ticks {
        let t_s = k as f64 * cfg.period_s;
        let until = match segment {
            Segment::Hold { until_s, .. } | Segment::Track { until_s, .. } => until_s,
        };
        let (_, temp_c) = plant.measure();
        if temp_c > ceiling_c
            && !matches!(
                segment,
                Segment::Hold {
                    action: Action::FAN_ON,
                    ..
                }
            )
        {
            // What a lab's excitation script does at its ceiling: cool with the fan for a while.
            segment = Segment::Hold {
                action: Action::FAN_ON,
                until_s: (t_s + rng.random_range(15.0..30.0)).min(duration_s),
            };
            if let Some(c) = pid.as_mut() {
                c.reset();
            }
            observer.reset();
        } else if t_s >= until {
            segment = next_segment(&mut rng, t_s);
            if let Some(c) = pid.as_mut() {
                c.reset();
            }
            observer.reset();
        }
        let (setpoint_c, action) = match segment {
            Segment::Hold { action, .. } => (None, action),
            Segment::Track { setpoint_c, .. } => {
                let obs = observer.observe(t_s, cfg.period_s, setpoint_c, temp_c);
                let a = pid.as_mut().map_or(Action::OFF, |c| c.decide(&obs));
                (Some(setpoint_c), a)
            }
        };
        let act = action.actuation();
        rows.push(RecordingRow {
            t_s,
            setpoint_c,
            action: Some(action),
            duty_pct: act.duty_pct,
            fan: act.fan,
            temp_c,
            ambient_c: None,
            true_temp_c: None,
        });
        plant.step(act, cfg.period_s);
    }
    (Recording { rows }, spec)
}

/// The experiment's step at `t_s`, as a segment that lasts to the step's end.
fn scheduled_segment(experiment: &Experiment, t_s: f64) -> Segment {
    let Some((index, until_s)) = experiment.step_at(t_s, 0) else {
        return Segment::Hold {
            action: Action::OFF,
            until_s: f64::INFINITY,
        };
    };
    match experiment.steps[index].directive() {
        Directive::Setpoint(setpoint_c) => Segment::Track {
            setpoint_c,
            until_s,
        },
        Directive::Hold(action) => Segment::Hold { action, until_s },
    }
}

/// Alternate ~6-minute blocks: open-loop excitation, then closed-loop tracking.
fn random_segment(rng: &mut ChaCha8Rng, t_s: f64, duration_s: f64) -> Segment {
    let block = ((t_s / 360.0).floor() as i64) % 2;
    if block == 0 {
        // Open loop: a duty step held 15–60 s, or a fan pulse of 10–30 s.
        if rng.random_bool(0.2) {
            Segment::Hold {
                action: Action::FAN_ON,
                until_s: (t_s + rng.random_range(10.0..30.0)).min(duration_s),
            }
        } else {
            // 0–70 % duty: enough to cross the whole 35–70 °C range without parking at the ceiling.
            let idx = rng.random_range(0..=7);
            Segment::Hold {
                action: Action::from_index(idx).unwrap_or(Action::OFF),
                until_s: (t_s + rng.random_range(15.0..60.0)).min(duration_s),
            }
        }
    } else {
        Segment::Track {
            setpoint_c: f64::from(rng.random_range(35..=70)),
            until_s: (t_s + rng.random_range(60.0..150.0)).min(duration_s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sessions_are_reproducible_cover_the_range_and_mix_open_and_closed_loop() {
        let cfg = SynthConfig::new(vec![EffectKind::SensorLag], 4, 20.0);
        let (a, spec) = generate(&cfg);
        let (b, _) = generate(&cfg);
        assert_eq!(a.rows, b.rows);
        assert_eq!(a.rows.len(), 2400);
        assert!(spec.hidden.sensor_lag.is_some() && spec.hidden.latent_heat.is_none());
        let open = a.rows.iter().filter(|r| r.setpoint_c.is_none()).count();
        assert!(open > 600 && open < 1800, "{open} open-loop rows");
        let hi = a.rows.iter().map(|r| r.temp_c).fold(f64::MIN, f64::max);
        assert!(hi > 60.0 && hi < 85.0, "max {hi}");
        let other = generate(&SynthConfig {
            session: 1,
            ..cfg.clone()
        })
        .0;
        assert_ne!(a.rows, other.rows);
    }
}
