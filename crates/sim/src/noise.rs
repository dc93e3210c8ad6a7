//! Seeded noise sources.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Standard normal deviate (Box–Muller; one of the pair is discarded, which
/// keeps the stream a pure function of the RNG state).
pub fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.gen::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Rounds `x` to a multiple of `step` (no-op for step ≤ 0).
pub fn quantize(x: f64, step: f64) -> f64 {
    if step > 0.0 {
        (x / step).round() * step
    } else {
        x
    }
}
