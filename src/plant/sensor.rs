//! The temperature sensor: an NTC thermistor in a divider, read by an ADC.
//!
//! The conversion is the real chain the STM32 firmware implements (see
//! `proto/README.md` once the MCU link exists): temperature → NTC resistance
//! (Beta equation) → divider voltage → ADC counts → back to temperature. The
//! simulator measures through it, so its quantisation is the hardware's: about
//! 0.025 °C per count at 35 °C and 0.06 °C at 70 °C with the default parts.
//! An open thermistor reads as absolute zero and a short as +∞, which the
//! safety supervisor's range check turns into sensor faults.

use super::params::SensorParams;
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// The NTC/divider/ADC conversion, without noise: the firmware's own model of its divider
/// (`firmware/core`), so the simulated and the real firmware agree.
pub use smagrip_mcu_core::thermistor::Thermistor;

impl From<&SensorParams> for Thermistor {
    fn from(p: &SensorParams) -> Thermistor {
        Thermistor::new(p.r25_ohm, p.beta_k, p.series_resistor_ohm, p.adc_bits)
    }
}

/// Thermistor plus white noise: what the controller sees.
#[derive(Debug, Clone)]
pub struct Sensor {
    thermistor: Thermistor,
    noise: Option<Normal<f64>>,
}

impl Sensor {
    pub fn new(params: &SensorParams) -> Sensor {
        let noise = (params.noise_std_c > 0.0)
            .then(|| Normal::new(0.0, params.noise_std_c).ok())
            .flatten();
        Sensor {
            thermistor: Thermistor::from(params),
            noise,
        }
    }

    pub fn thermistor(&self) -> &Thermistor {
        &self.thermistor
    }

    /// One reading of a sensing element at `element_c`: noise, then quantisation.
    /// Returns the ADC counts and the temperature they convert to.
    pub fn read<R: Rng + ?Sized>(&self, element_c: f64, rng: &mut R) -> (u32, f64) {
        let noisy = match &self.noise {
            Some(n) => element_c + n.sample(rng),
            None => element_c,
        };
        let counts = self.thermistor.counts(noisy);
        (counts, self.thermistor.temperature_c(counts))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::PlantParams;
    use rand::SeedableRng;

    fn thermistor() -> Thermistor {
        Thermistor::from(&PlantParams::nominal().sensor)
    }

    #[test]
    fn conversion_inverts_within_one_count() {
        let t = thermistor();
        for temp in [0.0, 25.0, 35.0, 52.3, 70.0, 80.0, 120.0] {
            let back = t.temperature_c(t.counts(temp));
            assert!(
                (back - temp).abs() <= t.resolution_c(temp),
                "{temp} -> {back}"
            );
        }
        // R(25 °C) = R25 by definition, so the divider sits at half scale.
        assert_eq!(t.counts(25.0), 2048);
    }

    #[test]
    fn resolution_matches_the_documented_figures() {
        let t = thermistor();
        assert!((t.resolution_c(35.0) - 0.025).abs() < 0.005);
        assert!((t.resolution_c(70.0) - 0.058).abs() < 0.01);
    }

    #[test]
    fn open_and_short_read_as_impossible_temperatures() {
        let t = thermistor();
        assert_eq!(t.temperature_c(0), f64::INFINITY);
        assert_eq!(t.temperature_c(t.full_scale_counts), -273.15);
    }

    #[test]
    fn noise_has_the_configured_spread() {
        let mut params = PlantParams::nominal().sensor;
        params.noise_std_c = 0.2;
        let s = Sensor::new(&params);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let readings: Vec<f64> = (0..20_000).map(|_| s.read(50.0, &mut rng).1).collect();
        let mean = readings.iter().sum::<f64>() / readings.len() as f64;
        let var = readings.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / readings.len() as f64;
        assert!((mean - 50.0).abs() < 0.01, "mean {mean}");
        assert!((var.sqrt() - 0.2).abs() < 0.01, "std {}", var.sqrt());
    }
}
