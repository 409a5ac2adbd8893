//! Springs side by side: each its own [`Plant`], and the heat one chamber's
//! air carries to its neighbours ([`CouplingParams`](super::CouplingParams)).
//!
//! The gripper's springs sit in separate chambers, but a hot chamber warms the
//! one next to it. Over each step the coupling heat into spring *i* is held at
//! `G_i · Σ_{j = i ± 1} (T_j − T_i)` from the true spring temperatures at the
//! step's start: the coupling's time constant (m·c / G, minutes) is far longer
//! than a control period, so the explicit hold is exact enough. The daemon's
//! simulator and the MCU emulator both step their springs through this.

use super::Plant;
use crate::actions::Actuation;

/// Plants in chamber order (index ± 1 are neighbours).
#[derive(Debug, Clone)]
pub struct CoupledPlants {
    plants: Vec<Plant>,
}

impl CoupledPlants {
    pub fn new(plants: Vec<Plant>) -> CoupledPlants {
        CoupledPlants { plants }
    }

    pub fn plants(&self) -> &[Plant] {
        &self.plants
    }

    pub fn plant_mut(&mut self, index: usize) -> Option<&mut Plant> {
        self.plants.get_mut(index)
    }

    pub fn len(&self) -> usize {
        self.plants.len()
    }

    pub fn is_empty(&self) -> bool {
        self.plants.is_empty()
    }

    /// Simulated seconds since the start (every plant keeps the same clock).
    pub fn t_s(&self) -> f64 {
        self.plants.first().map_or(0.0, Plant::t_s)
    }

    /// The coupling heat into each spring now, W.
    pub fn coupling_w(&self) -> Vec<f64> {
        let temps: Vec<f64> = self.plants.iter().map(Plant::true_temp_c).collect();
        self.plants
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let Some(c) = p.params().coupling else {
                    return 0.0;
                };
                let neighbours = [i.checked_sub(1), Some(i + 1)];
                neighbours
                    .into_iter()
                    .flatten()
                    .filter_map(|j| temps.get(j))
                    .map(|t_j| c.neighbour_conductance_w_per_k * (t_j - temps[i]))
                    .sum()
            })
            .collect()
    }

    /// Command each plant's actuation (in order; missing ones: idle) and advance all by `dt_s`.
    pub fn step(&mut self, actuations: &[Actuation], dt_s: f64) {
        let q = self.coupling_w();
        for (i, plant) in self.plants.iter_mut().enumerate() {
            plant.set_coupled_heat_w(q[i]);
            let a = actuations.get(i).copied().unwrap_or(Actuation {
                duty_pct: 0.0,
                fan: false,
            });
            plant.step(a, dt_s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actions::Action;
    use crate::plant::{CouplingParams, PlantParams};

    fn pair(g: Option<f64>) -> CoupledPlants {
        let mut p = PlantParams::nominal();
        p.coupling = g.map(|g| CouplingParams {
            neighbour_conductance_w_per_k: g,
        });
        CoupledPlants::new(vec![Plant::new(p.clone(), 1), Plant::new(p, 2)])
    }

    #[test]
    fn a_hot_neighbour_warms_an_idle_spring_only_when_coupled() {
        let hot = Action::FULL_HEAT.actuation();
        let idle = Action::OFF.actuation();
        let run = |g| {
            let mut set = pair(g);
            for _ in 0..600 {
                set.step(&[hot, idle], 0.5);
            }
            (set.plants()[0].true_temp_c(), set.plants()[1].true_temp_c())
        };
        let (hot_alone, idle_alone) = run(None);
        let (hot_coupled, idle_coupled) = run(Some(0.01));
        let ambient = PlantParams::nominal().environment.ambient_c;
        assert!((idle_alone - ambient).abs() < 1e-9, "{idle_alone}");
        assert!(idle_coupled > ambient + 1.0, "{idle_coupled}");
        assert!(
            hot_coupled < hot_alone,
            "the hot spring loses what its neighbour gains"
        );
        // Energy goes from hot to cold only: the idle one stays well below its neighbour.
        assert!(idle_coupled < hot_coupled - 10.0);
    }

    #[test]
    fn uncoupled_springs_step_exactly_as_alone() {
        let a = Action::heat_level(6).actuation();
        let mut set = pair(None);
        let mut alone = Plant::new(PlantParams::nominal(), 1);
        for _ in 0..200 {
            set.step(&[a, a], 0.5);
            alone.step(a, 0.5);
        }
        assert_eq!(set.plants()[0].true_temp_c(), alone.true_temp_c());
    }
}
