//! ISO 8608 displacement PSD: G_d(n) = G_d(n0) (n/n0)^(−w), n0 = 0.1 cycles/m, w = 2 for the standard
//! classes, whose geometric means G_d(n0) run from 16e-6 m³ (A) by factors of 4 to 262144e-6 m³ (H).

use crate::config::RoadSettings;

/// G_d(n) in m³ (m²/(cycle/m)).
pub fn displacement_psd(settings: &RoadSettings, n: f64) -> f64 {
    settings.gd_n0_value() * libm::pow(n / settings.n0, -settings.waviness)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::RoadClass;

    #[test]
    fn class_values() {
        let expect = [
            16.0, 64.0, 256.0, 1024.0, 4096.0, 16384.0, 65536.0, 262144.0,
        ];
        let classes = [
            RoadClass::A,
            RoadClass::B,
            RoadClass::C,
            RoadClass::D,
            RoadClass::E,
            RoadClass::F,
            RoadClass::G,
            RoadClass::H,
        ];
        for (c, e) in classes.iter().zip(expect) {
            assert!((c.gd_n0() / 1e-6 - e).abs() < 1e-9 * e);
        }
        let s = RoadSettings::default();
        assert!((displacement_psd(&s, 0.1) - 16e-6).abs() < 1e-18);
        assert!((displacement_psd(&s, 1.0) - 16e-8).abs() < 1e-20);
    }
}
