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

const KELVIN_OFFSET: f64 = 273.15;
const T25_K: f64 = 25.0 + KELVIN_OFFSET;

/// The NTC/divider/ADC conversion, without noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thermistor {
    r25_ohm: f64,
    beta_k: f64,
    series_resistor_ohm: f64,
    full_scale_counts: u32,
}

impl Thermistor {
    pub fn new(params: &SensorParams) -> Thermistor {
        Thermistor {
            r25_ohm: params.r25_ohm,
            beta_k: params.beta_k,
            series_resistor_ohm: params.series_resistor_ohm,
            full_scale_counts: (1u32 << params.adc_bits) - 1,
        }
    }

    /// Largest ADC reading.
    pub fn full_scale_counts(&self) -> u32 {
        self.full_scale_counts
    }

    /// NTC resistance at a temperature (Beta model).
    pub fn resistance_ohm(&self, temp_c: f64) -> f64 {
        let t_k = temp_c + KELVIN_OFFSET;
        self.r25_ohm * (self.beta_k * (1.0 / t_k - 1.0 / T25_K)).exp()
    }

    /// ADC counts the divider produces at a temperature (nearest count, clamped).
    pub fn counts(&self, temp_c: f64) -> u32 {
        if temp_c.is_nan() {
            return 0;
        }
        let r = self.resistance_ohm(temp_c);
        let ratio = r / (r + self.series_resistor_ohm);
        let counts = (ratio * f64::from(self.full_scale_counts)).round();
        counts.clamp(0.0, f64::from(self.full_scale_counts)) as u32
    }

    /// Temperature the firmware reports for an ADC reading. 0 counts (short)
    /// gives +∞ and full scale (open) gives −273.15 °C. The firmware's own
    /// conversion (`firmware/core`), so the simulated and the real firmware agree.
    pub fn temperature_c(&self, counts: u32) -> f64 {
        self.firmware().temperature_c(counts)
    }

    /// The same divider as the firmware sees it.
    pub fn firmware(&self) -> smagrip_mcu_core::thermistor::Thermistor {
        smagrip_mcu_core::thermistor::Thermistor {
            r25_ohm: self.r25_ohm,
            beta_k: self.beta_k,
            series_resistor_ohm: self.series_resistor_ohm,
            full_scale_counts: self.full_scale_counts,
        }
    }

    /// Temperature step of one ADC count near `temp_c`.
    pub fn resolution_c(&self, temp_c: f64) -> f64 {
        let c = self.counts(temp_c);
        (self.temperature_c(c.saturating_sub(1)) - self.temperature_c(c)).abs()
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
            thermistor: Thermistor::new(params),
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
        Thermistor::new(&PlantParams::nominal().sensor)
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
        assert_eq!(t.temperature_c(t.full_scale_counts()), -273.15);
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
