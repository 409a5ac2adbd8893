//! The free parameters of a fit, and their mapping onto a plant file.
//!
//! The optimiser works on an unconstrained vector θ; each entry maps to one
//! physical parameter through a transform that keeps it physical (log for
//! positive quantities, logistic for an emissivity, offsets plus log-widths
//! for the transformation windows so their order cannot flip). The nominal
//! parameters — heat capacity, h·A fan off and on, ambient — are free in
//! every fit, because an added effect shifts what they should be; heater
//! power is held (see [`NOMINAL`]).

use super::candidates::candidate;
use crate::plant::PlantParams;
use crate::plant::effects::EffectKind;

/// How θ maps to a physical value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transform {
    /// value = exp(θ)
    Log,
    /// value = min + exp(θ): a time constant or capacity below `min` is
    /// invisible at the sampling period and would only make the integrator
    /// take tiny steps.
    LogAbove { min: f64 },
    /// value = θ · scale
    Linear { scale: f64 },
    /// value = 1 / (1 + exp(−θ))
    Logistic,
    /// value = min · (max/min)^σ(θ): positive and inside a physical range
    /// (an enclosure of a tonne of water could mimic a drifting room).
    LogBounded { min: f64, max: f64 },
}

/// Where a bounded value at the edge of its range starts, as a fraction of
/// the range in the logistic's argument: a hair inside (a fan-exchange ratio
/// of 1 starts at 1.005). At the 10⁻⁶ the logistic was clamped to before, the
/// value's slope is 10⁻⁶ of its slope inside, the Jacobian's column nearly
/// zero and its Marquardt damping with it: the first step in it was ~10⁴ in θ,
/// every trial step was refused and the fit stopped where it started
/// (`sysid --refit` of a plant file with a chamber the fan does not ventilate,
/// docs/sysid.md).
const EDGE_START: f64 = 1e-3;

impl Transform {
    pub fn to_value(self, theta: f64) -> f64 {
        match self {
            Transform::Log => theta.exp(),
            Transform::LogAbove { min } => min + theta.exp(),
            Transform::Linear { scale } => theta * scale,
            Transform::Logistic => 1.0 / (1.0 + (-theta).exp()),
            Transform::LogBounded { min, max } => {
                min * (max / min).powf(1.0 / (1.0 + (-theta).exp()))
            }
        }
    }

    pub fn to_theta(self, value: f64) -> f64 {
        match self {
            Transform::Log => value.max(1e-12).ln(),
            Transform::LogAbove { min } => (value - min).max(1e-12).ln(),
            Transform::Linear { scale } => value / scale,
            Transform::Logistic => {
                let v = value.clamp(1e-6, 1.0 - 1e-6);
                (v / (1.0 - v)).ln()
            }
            Transform::LogBounded { min, max } => {
                let u = ((value / min).ln() / (max / min).ln()).clamp(EDGE_START, 1.0 - EDGE_START);
                (u / (1.0 - u)).ln()
            }
        }
    }

    /// d value / d θ, for propagating uncertainty.
    pub fn slope(self, theta: f64) -> f64 {
        match self {
            Transform::Log | Transform::LogAbove { .. } => theta.exp(),
            Transform::Linear { scale } => scale,
            Transform::Logistic => {
                let v = self.to_value(theta);
                v * (1.0 - v)
            }
            Transform::LogBounded { min, max } => {
                let u = 1.0 / (1.0 + (-theta).exp());
                self.to_value(theta) * (max / min).ln() * u * (1.0 - u)
            }
        }
    }
}

/// One free parameter: which effect it belongs to (`None`: the nominal model),
/// its name in plant files and reports, and its transform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FreeParam {
    pub effect: Option<EffectKind>,
    pub name: &'static str,
    pub transform: Transform,
    /// The lower edge of its range is a physical value (e.g. a fan that does
    /// not ventilate), not a sign of mimicry: a fit may sit there.
    pub floor_ok: bool,
}

const fn p(effect: Option<EffectKind>, name: &'static str, transform: Transform) -> FreeParam {
    FreeParam {
        effect,
        name,
        transform,
        floor_ok: false,
    }
}

/// The nominal model's free four. Heater power is not among them: a
/// temperature trajectory only determines the ratios P/C and h·A/C (scale C,
/// P and h·A together and Eq. 2 is unchanged), so power is held at the plant
/// file's value — the one quantity a lab measures directly (V·I at the MOSFET)
/// — and heat capacity and h are identified relative to it.
pub const NOMINAL: [FreeParam; 4] = [
    p(None, "heat_capacity_j_per_k", Transform::Log),
    p(None, "conductance_fan_off_w_per_k", Transform::Log),
    p(None, "conductance_fan_on_w_per_k", Transform::Log),
    p(None, "ambient_c", Transform::Linear { scale: 1.0 }),
];

/// An effect's fitted parameters, in θ order ([`super::candidates`] has them),
/// with its richer form's after them if `refined`.
pub fn effect_params(kind: EffectKind, refined: bool) -> Vec<FreeParam> {
    let c = candidate(kind);
    let extra = c.extension.as_ref().filter(|_| refined).map(|x| x.params);
    c.params
        .iter()
        .chain(extra.into_iter().flatten())
        .map(|c| FreeParam {
            floor_ok: c.floor_ok,
            ..p(Some(kind), c.name, c.transform)
        })
        .collect()
}

/// The parameter vector of one model structure (nominal + some effects), and
/// optionally one room offset per experiment recording after them.
#[derive(Debug, Clone)]
pub struct Space {
    pub effects: Vec<EffectKind>,
    /// Effects fitted in their richer form (the candidate's `extension`).
    pub refined: Vec<EffectKind>,
    pub params: Vec<FreeParam>,
    /// How many recordings after the first have a room of their own: θ ends
    /// with that many offsets (°C) of their room from the first recording's
    /// (`sysid --room-per-experiment`). They describe the recordings, not the
    /// gripper, so they are not in the plant file and not in `params`.
    pub room_offsets: usize,
}

impl Space {
    pub fn new(effects: &[EffectKind]) -> Space {
        Space::refined(effects, &[])
    }

    /// Like [`Space::new`], with the effects of `refined` that are in
    /// `effects` and have a richer form fitted in it.
    pub fn refined(effects: &[EffectKind], refined: &[EffectKind]) -> Space {
        let mut effects = effects.to_vec();
        effects.sort();
        effects.dedup();
        let refined: Vec<EffectKind> = effects
            .iter()
            .copied()
            .filter(|e| refined.contains(e) && candidate(*e).extension.is_some())
            .collect();
        let mut params = NOMINAL.to_vec();
        for e in &effects {
            params.extend(effect_params(*e, refined.contains(e)));
        }
        Space {
            effects,
            refined,
            params,
            room_offsets: 0,
        }
    }

    /// The space a plant file's effects describe, each in the form it has.
    pub fn of_plant(plant: &PlantParams) -> Space {
        let effects = plant.effects.active();
        let refined: Vec<EffectKind> = effects
            .iter()
            .copied()
            .filter(|e| {
                candidate(*e)
                    .extension
                    .as_ref()
                    .is_some_and(|x| (x.values)(&plant.effects).is_some())
            })
            .collect();
        Space::refined(&effects, &refined)
    }

    /// This space with `effect` in its richer form.
    pub fn with_refined(&self, effect: EffectKind) -> Space {
        let mut refined = self.refined.clone();
        refined.push(effect);
        Space::refined(&self.effects, &refined).with_room_offsets(self.room_offsets)
    }

    /// The same space with `n` room offsets (one per recording after the first).
    pub fn with_room_offsets(mut self, n: usize) -> Space {
        self.room_offsets = n;
        self
    }

    /// Another model structure over the same recordings (the same room offsets).
    pub fn with_effects(&self, effects: &[EffectKind]) -> Space {
        Space::refined(effects, &self.refined).with_room_offsets(self.room_offsets)
    }

    /// Free parameters, the room offsets included.
    pub fn len(&self) -> usize {
        self.params.len() + self.room_offsets
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// θ for a plant (effects not switched on in it start from their defaults;
    /// the room offsets from 0).
    pub fn theta_of(&self, plant: &PlantParams) -> Vec<f64> {
        let mut plant = plant.clone();
        for e in &self.effects {
            plant.effects.enable_default(*e);
        }
        let values = self.values_of(&plant);
        self.params
            .iter()
            .zip(values)
            .map(|(fp, v)| fp.transform.to_theta(v))
            .chain(std::iter::repeat_n(0.0, self.room_offsets))
            .collect()
    }

    /// Start θ's room offsets where another fit of the same recordings left them.
    pub fn carry_room_offsets(&self, theta: &mut [f64], from: &Space, from_theta: &[f64]) {
        if from.room_offsets == self.room_offsets && self.room_offsets > 0 {
            let n = self.room_offsets;
            let (to, src) = (theta.len() - n, from_theta.len() - n);
            theta[to..].copy_from_slice(&from_theta[src..]);
        }
    }

    /// Where recording `k`'s room offset sits in θ (`k` ≥ 1 counts the
    /// recordings after the first), if this space fits one.
    pub fn room_offset_index(&self, k: usize) -> Option<usize> {
        (k >= 1 && k <= self.room_offsets).then(|| self.params.len() + k - 1)
    }

    /// Each recording's room relative to the first's, °C (the first's is 0;
    /// all 0 without room offsets). θ units are °C.
    pub fn room_offsets_c(&self, theta: &[f64]) -> Vec<f64> {
        let n = self.room_offsets;
        std::iter::once(0.0)
            .chain(theta[theta.len().saturating_sub(n)..].iter().copied())
            .collect()
    }

    /// Physical values in θ order (each effect's as its candidate row orders them).
    fn values_of(&self, plant: &PlantParams) -> Vec<f64> {
        let mut v = vec![
            plant.heat_capacity_j_per_k(),
            plant.conductance_w_per_k(false),
            plant.conductance_w_per_k(true),
            plant.environment.ambient_c,
        ];
        for kind in &self.effects {
            let c = candidate(*kind);
            v.extend((c.values)(&plant.effects));
            if let Some(x) = c.extension.as_ref().filter(|_| self.refined.contains(kind)) {
                v.extend((x.values)(&plant.effects).unwrap_or_else(x.plain));
            }
        }
        v
    }

    /// The plant θ describes: `base` with the nominal parameters replaced and
    /// exactly this space's effects switched on.
    pub fn plant(&self, base: &PlantParams, theta: &[f64]) -> PlantParams {
        let v: Vec<f64> = self
            .params
            .iter()
            .zip(theta)
            .map(|(fp, t)| fp.transform.to_value(*t))
            .collect();
        let mut plant = base.clone();
        plant.effects = Default::default();
        plant.spring.specific_heat_j_per_kg_k = v[0] / plant.spring.mass_kg;
        plant.convection.h_natural_w_per_m2_k = v[1] / plant.spring.surface_area_m2;
        plant.convection.h_forced_w_per_m2_k = v[2] / plant.spring.surface_area_m2;
        plant.environment.ambient_c = v[3];
        let mut i = NOMINAL.len();
        for kind in &self.effects {
            let c = candidate(*kind);
            let n = c.params.len();
            (c.apply)(&mut plant, &v[i..i + n], base);
            i += n;
            if let Some(x) = c.extension.as_ref().filter(|_| self.refined.contains(kind)) {
                let m = x.params.len();
                (x.apply)(&mut plant, &v[i..i + m]);
                i += m;
            }
        }
        plant
    }

    /// The θ range of `effect`'s parameters, if it is in this space.
    pub fn range_of(&self, effect: EffectKind) -> Option<std::ops::Range<usize>> {
        let start = self.params.iter().position(|p| p.effect == Some(effect))?;
        let n = self
            .params
            .iter()
            .filter(|p| p.effect == Some(effect))
            .count();
        Some(start..start + n)
    }

    /// Named physical values with standard errors (`std_theta` in θ units),
    /// for one effect (`Some`, under the plant file's names) or the nominal model (`None`).
    pub fn params_of(
        &self,
        effect: Option<EffectKind>,
        theta: &[f64],
        std_theta: &[f64],
    ) -> Vec<(String, f64, f64)> {
        let rows: Vec<(&'static str, f64, f64)> = self
            .params
            .iter()
            .enumerate()
            .filter(|(_, fp)| fp.effect == effect)
            .map(|(i, fp)| {
                let value = fp.transform.to_value(theta[i]);
                let std = (fp.transform.slope(theta[i])
                    * std_theta.get(i).copied().unwrap_or(f64::NAN))
                .abs();
                (fp.name, value, std)
            })
            .collect();
        let rows = match effect {
            Some(kind) if !rows.is_empty() => {
                let c = candidate(kind);
                let pairs: Vec<(f64, f64)> = rows.iter().map(|(_, v, s)| (*v, *s)).collect();
                let (own, extra) = pairs.split_at(c.params.len().min(pairs.len()));
                let mut named = (c.report)(own);
                if let Some(x) = c.extension.as_ref().filter(|_| !extra.is_empty()) {
                    named.extend((x.report)(own, extra));
                }
                named
            }
            _ => rows,
        };
        rows.into_iter()
            .map(|(n, v, s)| (n.to_owned(), v, s))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_value_at_its_ranges_edge_starts_where_the_fit_can_feel_it() {
        let t = Transform::LogBounded {
            min: 1.0,
            max: 200.0,
        };
        let (floor, inside) = (t.to_theta(1.0), t.to_theta(10.0));
        assert!(
            t.slope(floor) > 1e-4 * t.slope(inside),
            "{}",
            t.slope(floor)
        );
        assert!(
            (t.to_value(floor) - 1.0).abs() < 0.01,
            "{}",
            t.to_value(floor)
        );
        assert!((t.to_value(t.to_theta(200.0)) - 200.0).abs() < 2.0);
    }

    #[test]
    fn theta_round_trips_through_a_plant() {
        let base = PlantParams::nominal();
        let space = Space::new(&EffectKind::ALL);
        let theta = space.theta_of(&base);
        let plant = space.plant(&base, &theta);
        assert_eq!(plant.effects.active(), EffectKind::ALL.to_vec());
        let back = space.theta_of(&plant);
        for (a, b) in theta.iter().zip(&back) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        plant.validate().unwrap();
        assert!((plant.heat_capacity_j_per_k() - base.heat_capacity_j_per_k()).abs() < 1e-12);
    }

    #[test]
    fn a_refined_effect_carries_its_extra_parameters_through_theta_and_the_plant_file() {
        let base = PlantParams::nominal();
        let plain = Space::new(&[EffectKind::EnclosureHeating, EffectKind::Radiation]);
        let richer = plain.with_refined(EffectKind::EnclosureHeating);
        assert_eq!(richer.params.len(), plain.params.len() + 2);
        assert_eq!(richer.refined, [EffectKind::EnclosureHeating]);
        // A candidate without a richer form is not refined.
        assert!(plain.with_refined(EffectKind::Radiation).refined.is_empty());
        let mut theta = richer.theta_of(&base);
        let walls = richer.range_of(EffectKind::EnclosureHeating).unwrap();
        assert_eq!(walls.len(), 5);
        theta[walls.end - 2] = 0.5;
        let plant = richer.plant(&base, &theta);
        let e = plant.effects.enclosure_heating.unwrap();
        assert!(e.wall().is_some());
        // The plant file's space is the refined one, and θ comes back.
        let again = Space::of_plant(&plant);
        assert_eq!(again.refined, [EffectKind::EnclosureHeating]);
        for (a, b) in theta.iter().zip(again.theta_of(&plant)) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        // Other structures of the same fit keep the form.
        let wider = richer.with_effects(&[EffectKind::EnclosureHeating, EffectKind::Radiation]);
        assert_eq!(wider.refined, [EffectKind::EnclosureHeating]);
        let names: Vec<String> = richer
            .params_of(
                Some(EffectKind::EnclosureHeating),
                &theta,
                &vec![0.0; theta.len()],
            )
            .into_iter()
            .map(|(n, _, _)| n)
            .collect();
        assert!(
            names.contains(&"wall_heat_capacity_j_per_k".to_string()),
            "{names:?}"
        );
    }

    #[test]
    fn room_offsets_ride_at_the_end_of_theta_and_stay_out_of_the_plant() {
        let base = PlantParams::nominal();
        let space = Space::new(&[EffectKind::Radiation]).with_room_offsets(2);
        let mut theta = space.theta_of(&base);
        assert_eq!(theta.len(), space.params.len() + 2);
        assert_eq!(space.room_offsets_c(&theta), [0.0, 0.0, 0.0]);
        let n = theta.len();
        theta[n - 2] = 3.0;
        theta[n - 1] = -1.5;
        assert_eq!(space.room_offsets_c(&theta), [0.0, 3.0, -1.5]);
        assert_eq!(
            space.room_offset_index(0),
            None,
            "the session's room is the plant's"
        );
        assert_eq!(space.room_offset_index(2).map(|j| theta[j]), Some(-1.5));
        assert_eq!(space.room_offset_index(3), None);
        let plant = space.plant(&base, &theta);
        assert_eq!(plant.environment.ambient_c, base.environment.ambient_c);
        // Another structure of the same recordings starts from where this one left them.
        let wider = space.with_effects(&[EffectKind::Radiation, EffectKind::SensorLag]);
        let mut start = wider.theta_of(&base);
        wider.carry_room_offsets(&mut start, &space, &theta);
        assert_eq!(wider.room_offsets_c(&start), [0.0, 3.0, -1.5]);
        assert_eq!(Space::new(&[]).room_offsets_c(&[1.0, 2.0, 3.0, 4.0]), [0.0]);
    }

    #[test]
    fn latent_heat_is_reported_with_the_plant_file_names() {
        let space = Space::new(&[EffectKind::LatentHeat]);
        let theta = space.theta_of(&PlantParams::nominal());
        let std = vec![0.0; theta.len()];
        let names: Vec<String> = space
            .params_of(Some(EffectKind::LatentHeat), &theta, &std)
            .into_iter()
            .map(|(n, _, _)| n)
            .collect();
        assert_eq!(
            names,
            [
                "enthalpy_j",
                "heating_start_c",
                "heating_end_c",
                "cooling_start_c",
                "cooling_end_c"
            ]
        );
    }
}
