//! The reference the DQN's network aims at after a setpoint change: a
//! critically damped path from the reading to the new setpoint, instead of
//! the step itself.
//!
//! With a thermistor that lags the spring and a heater that acts a period or
//! two after the command, a policy that sees a large error heats at full duty
//! until the *reading* arrives, and by then the spring is already past the
//! setpoint: on the synth plants most of the network's overshoot happens on
//! that approach. Handed an error against a reference that starts at the
//! reading and slows down as it nears the setpoint, the network never sees a
//! large error and arrives slowly. This is the classical reference prefilter
//! of two-degree-of-freedom control; the MPC has its own form of it
//! (`mpc.reference_time_s`). The price is time: the approach to a 15 °C step
//! takes about five time constants instead of the heater's fastest rise.

/// Two first-order lags in series, each of time constant `time_s`, started at
/// the reading when regulation starts (or the controller takes over); a new
/// setpoint then redirects them from wherever they are, so a step after the
/// path has arrived starts from the old setpoint, a change in mid-approach
/// bends the path without a jump, and a ramp of setpoints is followed about
/// two time constants late (instead of the path restarting at every tick).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    time_s: f64,
    /// The two lags' outputs (°C); the second is the reference.
    lags_c: [f64; 2],
    /// Whether the lags hold a path (`false`: start at the next finite reading).
    started: bool,
}

impl Reference {
    /// A reference with lags of `time_s` each (0: the reference is the setpoint).
    pub fn new(time_s: f64) -> Reference {
        Reference {
            time_s,
            lags_c: [0.0; 2],
            started: false,
        }
    }

    /// Advance one period of `dt_s` towards `setpoint_c` (starting at the
    /// reading `measured_c` if no path is under way); returns how far the
    /// reference sits from the setpoint (°C; negative on the way up). Until a
    /// finite reading arrives there is no path and the target is the setpoint.
    pub fn update(&mut self, setpoint_c: f64, measured_c: f64, dt_s: f64) -> f64 {
        if self.time_s.is_nan() || self.time_s <= 0.0 || !setpoint_c.is_finite() {
            return 0.0;
        }
        if !self.started {
            if !measured_c.is_finite() {
                return 0.0;
            }
            self.lags_c = [measured_c; 2];
            self.started = true;
        }
        if dt_s.is_finite() && dt_s > 0.0 {
            let a = 1.0 - (-dt_s / self.time_s).exp();
            self.lags_c[0] += (setpoint_c - self.lags_c[0]) * a;
            self.lags_c[1] += (self.lags_c[0] - self.lags_c[1]) * a;
        }
        self.lags_c[1] - setpoint_c
    }

    /// Start afresh at the reading of the next update (a new regulation, a
    /// controller switch).
    pub fn reset(&mut self) {
        self.started = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The path of a step from 25 to 40 °C when the reading stays where it was.
    fn path(time_s: f64, periods: usize) -> Vec<f64> {
        let mut r = Reference::new(time_s);
        (0..periods).map(|_| r.update(40.0, 25.0, 0.5)).collect()
    }

    #[test]
    fn starts_at_the_reading_and_rises_monotonically_to_the_setpoint() {
        let p = path(15.0, 2000);
        // After one period it has barely left the reading (two lags: zero initial slope).
        assert!(p[0] < -14.9, "{}", p[0]);
        assert!(p[..400].windows(2).all(|w| w[1] > w[0]), "rises");
        assert!(p.windows(2).all(|w| w[1] >= w[0]), "never falls back");
        assert!(p.iter().all(|&x| x <= 0.0), "never passes the setpoint");
        // Critically damped: (1 + t/τ)·e^(−t/τ) of the step is left at t.
        let t_s = 75.0;
        let left = 15.0 * (1.0 + t_s / 15.0) * (-t_s / 15.0f64).exp();
        let at = p[(t_s / 0.5) as usize - 1];
        assert!((at + left).abs() < 0.05, "{at} against {}", -left);
        assert!(p[1999].abs() < 1e-9);
    }

    #[test]
    fn a_longer_time_constant_is_a_slower_path() {
        let fast = path(5.0, 100);
        let slow = path(15.0, 100);
        assert!(fast.iter().zip(&slow).skip(1).all(|(f, s)| f > s));
    }

    #[test]
    fn zero_time_constant_is_the_setpoint_itself() {
        assert!(path(0.0, 10).iter().all(|&x| x == 0.0));
    }

    #[test]
    fn a_new_setpoint_redirects_the_path_and_a_reset_restarts_it_at_the_reading() {
        let mut r = Reference::new(10.0);
        for _ in 0..400 {
            r.update(40.0, 30.0, 0.5);
        }
        assert!(r.update(40.0, 39.9, 0.5).abs() < 1e-6, "converged");
        // Down to 35 °C: the path leaves from where it was (40 °C), not from the reading.
        let first = r.update(35.0, 39.0, 0.5);
        assert!((first - 5.0).abs() < 0.05, "{first}");
        r.reset();
        let again = r.update(35.0, 37.0, 0.5);
        assert!((again - 2.0).abs() < 0.05, "{again}");
    }

    #[test]
    fn a_ramp_of_setpoints_is_followed_two_time_constants_late() {
        // 0.1 °C/s for 600 s from 30 °C, the reading elsewhere: a setpoint
        // that changes at every tick must not restart the path each time.
        let mut r = Reference::new(10.0);
        let mut lag_s = 0.0;
        for k in 0..1200 {
            let setpoint_c = 30.0 + 0.1 * 0.5 * k as f64;
            let offset_c = r.update(setpoint_c, 30.0, 0.5);
            lag_s = -offset_c / 0.1;
        }
        assert!((lag_s - 20.0).abs() < 1.0, "{lag_s} s behind");
    }

    #[test]
    fn a_reading_that_is_not_a_number_does_not_poison_it() {
        let mut r = Reference::new(10.0);
        // No finite reading yet: no path, the target is the setpoint.
        assert_eq!(r.update(40.0, f64::NAN, 0.5), 0.0);
        // The first finite reading starts it.
        assert!(r.update(40.0, 30.0, 0.5) < -9.9);
        assert!(r.update(40.0, 30.0, f64::NAN).is_finite());
        assert!(r.update(40.0, f64::NAN, 0.5).is_finite());
        assert_eq!(r.update(f64::NAN, 30.0, 0.5), 0.0);
    }
}
