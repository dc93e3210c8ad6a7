//! Seeded noise sources.

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Standard normal deviate from `rand_distr` (ziggurat), so the stream stays
/// a pure function of the seeded RNG's state.
pub fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// Rounds `x` to a multiple of `step` (no-op for step ≤ 0).
pub fn quantize(x: f64, step: f64) -> f64 {
    if step > 0.0 {
        (x / step).round() * step
    } else {
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// The simulator's sensor noise must be standard normal: over 200 000
    /// draws the mean is 0 and the variance 1 within 5 standard errors, and
    /// the tails match Φ (P(|z| > 2) = 4.55 %).
    #[test]
    fn gaussian_is_standard_normal() {
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let n = 200_000;
        let z: Vec<f64> = (0..n).map(|_| gaussian(&mut rng)).collect();
        let mean = z.iter().sum::<f64>() / n as f64;
        let var = z.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let tail = z.iter().filter(|v| v.abs() > 2.0).count() as f64 / n as f64;
        let se = (1.0 / n as f64).sqrt();
        assert!(mean.abs() < 5.0 * se, "mean {mean}");
        assert!(
            (var - 1.0).abs() < 5.0 * (2.0f64).sqrt() * se,
            "variance {var}"
        );
        let p = 0.0455;
        assert!(
            (tail - p).abs() < 5.0 * (p * (1.0 - p) / n as f64).sqrt(),
            "tail {tail}"
        );
    }

    /// Same seed, same stream: recordings are reproducible from their seed.
    #[test]
    fn gaussian_stream_is_a_function_of_the_seed() {
        let draw = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (0..8).map(|_| gaussian(&mut rng)).collect::<Vec<_>>()
        };
        assert_eq!(draw(7), draw(7));
        assert_ne!(draw(7), draw(8));
    }

    /// Quantisation rounds to the nearest multiple and leaves x alone for a
    /// non-positive step.
    #[test]
    fn quantize_rounds_to_the_step() {
        assert_eq!(quantize(0.26, 0.1), 0.30000000000000004);
        assert_eq!(quantize(-0.24, 0.1), -0.2);
        assert_eq!(quantize(1.234, 0.0), 1.234);
    }
}
