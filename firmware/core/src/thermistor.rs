//! An NTC thermistor in a divider read by an ADC (Beta model): °C → counts (what the ADC reads,
//! for simulated boards) and counts → °C (what the firmware reports), with the open and short
//! readings the firmware treats as sensor faults. The one model of the divider: the host's
//! plant (`smagrip::plant::Thermistor` is this type) and the QEMU board use it too.

/// 0 °C in kelvin.
pub const KELVIN_OFFSET: f64 = 273.15;
/// 25 °C in kelvin, the Beta model's reference.
pub const T25_K: f64 = 25.0 + KELVIN_OFFSET;

use crate::float;

/// The divider: NTC to ground, `series_resistor_ohm` to the reference; counts rise with the
/// NTC's resistance (full scale = open thermistor, 0 = shorted).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thermistor {
    pub r25_ohm: f64,
    pub beta_k: f64,
    pub series_resistor_ohm: f64,
    pub full_scale_counts: u32,
}

/// What a reading says about the sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reading {
    Celsius(f64),
    /// Full scale: the thermistor (or its wire) is open.
    Open,
    /// Zero: the thermistor is shorted.
    Short,
}

impl Thermistor {
    pub fn new(r25_ohm: f64, beta_k: f64, series_resistor_ohm: f64, adc_bits: u8) -> Thermistor {
        Thermistor {
            r25_ohm,
            beta_k,
            series_resistor_ohm,
            full_scale_counts: (1u32 << adc_bits) - 1,
        }
    }

    /// Temperature for an ADC reading. 0 counts (short) gives +∞ and full scale (open)
    /// gives −273.15 °C.
    pub fn temperature_c(&self, counts: u32) -> f64 {
        let full = f64::from(self.full_scale_counts);
        let c = f64::from(counts.min(self.full_scale_counts));
        if c <= 0.0 {
            return f64::INFINITY;
        }
        if c >= full {
            return -KELVIN_OFFSET;
        }
        let r = self.series_resistor_ohm * c / (full - c);
        1.0 / (1.0 / T25_K + float::ln(r / self.r25_ohm) / self.beta_k) - KELVIN_OFFSET
    }

    /// NTC resistance at a temperature (Beta model).
    pub fn resistance_ohm(&self, temp_c: f64) -> f64 {
        let t_k = temp_c + KELVIN_OFFSET;
        self.r25_ohm * float::exp(self.beta_k * (1.0 / t_k - 1.0 / T25_K))
    }

    /// ADC counts the divider produces at a temperature (nearest count, clamped).
    pub fn counts(&self, temp_c: f64) -> u32 {
        if temp_c.is_nan() {
            return 0;
        }
        let r = self.resistance_ohm(temp_c);
        let ratio = r / (r + self.series_resistor_ohm);
        let counts = float::round(ratio * f64::from(self.full_scale_counts));
        counts.clamp(0.0, f64::from(self.full_scale_counts)) as u32
    }

    /// Temperature step of one ADC count near `temp_c`.
    pub fn resolution_c(&self, temp_c: f64) -> f64 {
        let c = self.counts(temp_c);
        (self.temperature_c(c.saturating_sub(1)) - self.temperature_c(c)).abs()
    }

    /// The reading, classified.
    pub fn read(&self, counts: u32) -> Reading {
        if counts >= self.full_scale_counts {
            Reading::Open
        } else if counts == 0 {
            Reading::Short
        } else {
            Reading::Celsius(self.temperature_c(counts))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_divider_midpoint_is_25_c_and_the_rails_are_faults() {
        // 10 kΩ NTC against 10 kΩ: half scale is 25 °C.
        let t = Thermistor::new(10_000.0, 3950.0, 10_000.0, 12);
        assert!((t.temperature_c(2047) - 25.0).abs() < 0.05);
        assert!(
            t.temperature_c(1000) > 50.0,
            "fewer counts: a hotter, lower-resistance NTC"
        );
        assert_eq!(t.read(4095), Reading::Open);
        assert_eq!(t.read(0), Reading::Short);
        assert!(matches!(t.read(2047), Reading::Celsius(_)));
    }
}
