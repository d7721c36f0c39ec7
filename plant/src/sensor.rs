//! The contact-force sensor: what robot `i`'s wrist sensor reports of `f_i`. Ideal by default;
//! optional Gaussian noise, a constant bias and a delay of whole ticks. Seeded, so a run is
//! reproducible; preallocated, so reading it never allocates.

use cotransport_hardware::Reading;
use cotransport_kinematics::Planar;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Sensor imperfections (all off by default).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ForceSensorConfig {
    /// Standard deviation of white Gaussian noise on every coupled component [N or N m].
    pub noise_std_n: f64,
    /// Constant bias added to every reading, `(τ, fx, fy)` in the world frame [N m, N, N].
    pub bias_n: [f64; 3],
    /// Reading delay in ticks: sample `k` reports `f(t_{k−d}⁻)` (zero before that exists).
    pub delay_ticks: usize,
    /// Seed of the noise generator.
    pub seed: u64,
}

/// The force sensors of all robots.
#[derive(Clone, Debug)]
pub struct ForceSensor {
    config: ForceSensorConfig,
    rng: ChaCha8Rng,
    /// Ring of the last `delay + 1` true force vectors, `robots` entries each.
    history: Vec<Planar>,
    robots: usize,
}

impl ForceSensor {
    /// Sensors for `robots` robots with the given imperfections.
    pub fn new(robots: usize, config: ForceSensorConfig) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            history: vec![Vector3::zeros(); robots * (config.delay_ticks + 1)],
            config,
            robots,
        }
    }

    /// Perfect sensors: the reading is the true force.
    pub fn ideal(robots: usize) -> Self {
        Self::new(robots, ForceSensorConfig::default())
    }

    /// The configuration.
    pub fn config(&self) -> &ForceSensorConfig {
        &self.config
    }

    /// Stores the true forces of tick `tick` and writes every robot's reading into `out`.
    /// Only the coupled components (`mask`) carry a reading.
    pub fn read_into(&mut self, tick: u64, truth: &[Planar], mask: Planar, out: &mut [Reading]) {
        let depth = self.config.delay_ticks + 1;
        let slot = (tick as usize % depth) * self.robots;
        self.history[slot..slot + self.robots].copy_from_slice(truth);
        let delayed = (tick as usize >= self.config.delay_ticks)
            .then(|| ((tick as usize - self.config.delay_ticks) % depth) * self.robots);
        let bias = Vector3::from(self.config.bias_n);
        for (i, o) in out.iter_mut().enumerate() {
            let mut f = delayed.map_or_else(Vector3::zeros, |d| self.history[d + i]);
            f += bias;
            if self.config.noise_std_n > 0.0 {
                for c in 0..3 {
                    let z: f64 = StandardNormal.sample(&mut self.rng);
                    f[c] += self.config.noise_std_n * z;
                }
            }
            o.force_n = f.component_mul(&mask).into();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delay_bias_and_noise() {
        let cfg = ForceSensorConfig { noise_std_n: 0.0, bias_n: [0.0, 1.0, -1.0], delay_ticks: 2, seed: 1 };
        let mut s = ForceSensor::new(1, cfg);
        let mask = Vector3::new(0.0, 1.0, 1.0);
        let mut out = [Reading::default()];
        let mut seen = vec![];
        for k in 0..5u64 {
            s.read_into(k, &[Vector3::new(9.0, k as f64, 0.0)], mask, &mut out);
            seen.push(out[0].force_n);
        }
        assert_eq!(seen[0], [0.0, 1.0, -1.0]);
        assert_eq!(seen[1], [0.0, 1.0, -1.0]);
        assert_eq!(seen[2], [0.0, 1.0, -1.0]); // f at tick 0 is 0
        assert_eq!(seen[4], [0.0, 3.0, -1.0]);

        let noisy = ForceSensorConfig { noise_std_n: 0.5, seed: 7, ..Default::default() };
        let mut a = ForceSensor::new(1, noisy);
        let mut b = ForceSensor::new(1, noisy);
        let (mut oa, mut ob) = ([Reading::default()], [Reading::default()]);
        let mut sum2 = 0.0;
        for k in 0..20_000u64 {
            a.read_into(k, &[Vector3::zeros()], mask, &mut oa);
            b.read_into(k, &[Vector3::zeros()], mask, &mut ob);
            assert_eq!(oa, ob, "same seed, same readings");
            sum2 += oa[0].force_n[1].powi(2);
            assert_eq!(oa[0].force_n[0], 0.0);
        }
        let std = (sum2 / 20_000.0).sqrt();
        assert!((std - 0.5).abs() < 0.02, "std {std}");
    }
}
