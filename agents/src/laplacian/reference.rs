//! The reference `r(t)` given only to the leader (section IV): a desired centre-of-mass
//! velocity for (29), a desired centre-of-mass position for (30)-(31).

/// A smooth reference signal.
#[derive(Clone, Debug, PartialEq)]
pub enum Reference {
    /// `r(t) = value` (Lemma 2).
    Constant { value: f64 },
    /// `r(t) = offset + amplitude sin(omega t + phase)`, a time-varying reference.
    Sine {
        offset: f64,
        amplitude: f64,
        omega_rad_s: f64,
        phase_rad: f64,
    },
}

impl Reference {
    /// `r(t)`.
    pub fn value(&self, t: f64) -> f64 {
        match *self {
            Self::Constant { value } => value,
            Self::Sine {
                offset,
                amplitude,
                omega_rad_s,
                phase_rad,
            } => offset + amplitude * (omega_rad_s * t + phase_rad).sin(),
        }
    }

    /// `dr/dt (t)`.
    pub fn rate(&self, t: f64) -> f64 {
        match *self {
            Self::Constant { .. } => 0.0,
            Self::Sine {
                amplitude,
                omega_rad_s,
                phase_rad,
                ..
            } => amplitude * omega_rad_s * (omega_rad_s * t + phase_rad).cos(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_rate_is_the_derivative_of_its_value() {
        let r = Reference::Sine {
            offset: 1.0,
            amplitude: 0.5,
            omega_rad_s: 0.3,
            phase_rad: 0.2,
        };
        let (t, h) = (2.0, 1e-6);
        let numeric = (r.value(t + h) - r.value(t - h)) / (2.0 * h);
        assert!((numeric - r.rate(t)).abs() < 1e-9);
        assert_eq!(Reference::Constant { value: 2.0 }.rate(t), 0.0);
    }
}
