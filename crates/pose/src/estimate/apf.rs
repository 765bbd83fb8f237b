//! One annealed particle filter run over a subset of the parameters (Deutscher & Reid's APF, as
//! `SCIENCE.md` §1 states it): per layer, evaluate, pick β by bisection so that a share α of the
//! particles survives (effective sample size / N = α), weight by `e^{βℓ}`, resample systematically,
//! and diffuse with `α ×` the weighted covariance of the surviving set ("soft partitioning": the
//! well-constrained parameters shrink fastest).
//!
//! The same code is the classic fixed filter (fixed N, fixed M, no early stop, every parameter at
//! once) and the adaptive one's inner loop (KLD-sampled N per layer, early stop when the best cost
//! stops improving); [`Anneal`] says which.

use geometry::rng::SplitMix64;
use rayon::prelude::*;

use super::cost::{FrameCost, Scratch};
use super::params::Space;

/// KLD-sampling (Fox 2003): particles are drawn until the number of occupied bins `k` of a reduced
/// key makes `n(k)` particles enough for error `epsilon` with probability `1 − delta`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kld {
    /// Bound on the KL divergence between the sample and the true posterior.
    pub epsilon: f64,
    /// Upper `1 − δ` quantile of the standard normal (2.33 for δ = 0.01).
    pub z: f64,
    /// Fewest particles per layer.
    pub n_min: usize,
    /// Most particles per layer.
    pub n_max: usize,
    /// Bin size of the key's positions, metres.
    pub bin_m: f64,
}

impl Kld {
    /// Particles needed for `k` occupied bins.
    pub fn needed(&self, k: usize) -> usize {
        if k <= 1 {
            return self.n_min;
        }
        let km1 = (k - 1) as f64;
        let a = 2.0 / (9.0 * km1);
        let n = km1 / (2.0 * self.epsilon) * (1.0 - a + a.sqrt() * self.z).powi(3);
        (n.ceil() as usize).clamp(self.n_min, self.n_max)
    }
}

/// How one annealing run is shaped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anneal {
    /// Particles per layer (the first layer's, and every layer's without KLD).
    pub particles: usize,
    /// Most layers.
    pub layers: usize,
    /// Survival rate, and the covariance shrink per layer.
    pub alpha: f64,
    /// Stop once a layer improves the best cost by less than this share (None: run every layer).
    pub min_improvement: Option<f64>,
    /// Particle count per layer after the first by KLD-sampling (None: fixed).
    pub kld: Option<Kld>,
}

/// Where a run starts: a parameter vector and, when the caller already has it, its cost (the best
/// of the search before, handed on: it need not be evaluated again).
#[derive(Debug, Clone, Copy)]
pub struct Start<'a> {
    /// The parameters.
    pub x: &'a [f64],
    /// Their cost against this frame, if known.
    pub cost: Option<f64>,
}

/// What a run found.
#[derive(Debug, Clone)]
pub struct Annealed {
    /// Lowest-cost parameter vector seen (the weighted mean of the last layer when that is lower).
    pub best: Vec<f64>,
    /// Its cost.
    pub best_cost: f64,
    /// Weighted standard deviation of each searched parameter over the last layer.
    pub spread: Vec<f64>,
    /// Cost evaluations used.
    pub evaluations: usize,
    /// Layers run.
    pub layers: usize,
}

/// Evaluates every particle in parallel, one scratch per rayon split.
pub(crate) fn evaluate(space: &Space, cost: &FrameCost<'_>, particles: &[Vec<f64>]) -> Vec<f64> {
    particles
        .par_iter()
        .with_min_len(4)
        .map_init(Scratch::default, |s, x| {
            space.to_frame(x, &mut s.frame);
            let c = cost.cost(s);
            if c.is_finite() { c } else { f64::MAX }
        })
        .collect()
}

/// The β at which `(Σw)² / (N Σw²) = alpha` for `w = e^{−β(c − c_min)}`, by bisection on log β.
pub fn anneal_beta(costs: &[f64], alpha: f64) -> f64 {
    let cmin = costs.iter().copied().fold(f64::INFINITY, f64::min);
    let n = costs.len() as f64;
    let survival = |beta: f64| {
        let (mut s, mut s2) = (0.0, 0.0);
        for &c in costs {
            let w = (-beta * (c - cmin)).exp();
            s += w;
            s2 += w * w;
        }
        s * s / (n * s2)
    };
    let (mut lo, mut hi) = (-12.0f64, 12.0f64); // log10 β
    if survival(10f64.powf(hi)) > alpha {
        return 10f64.powf(hi);
    }
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if survival(10f64.powf(mid)) > alpha {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    10f64.powf(0.5 * (lo + hi))
}

/// Systematic resampling: `n` indices drawn in proportion to `weights` with one uniform offset.
fn systematic(weights: &[f64], n: usize, rng: &mut SplitMix64) -> Vec<usize> {
    let total: f64 = weights.iter().sum();
    let step = total / n as f64;
    let mut u = rng.next_f64() * step;
    let (mut out, mut acc, mut i) = (Vec::with_capacity(n), weights[0], 0usize);
    for _ in 0..n {
        while u > acc && i + 1 < weights.len() {
            i += 1;
            acc += weights[i];
        }
        out.push(i);
        u += step;
    }
    out
}

/// Runs one annealing over parameters `dims` of `start.x` (the others stay as they are), with first
/// diffusion `sigma` (per entry of `dims`) and floor `sigma_min`. `key` maps a parameter vector to
/// the reduced key KLD-sampling bins on (only called when `shape.kld` is set).
#[allow(clippy::too_many_arguments)]
pub fn anneal(
    space: &Space,
    cost: &FrameCost<'_>,
    start: Start<'_>,
    dims: &[usize],
    sigma: &[f64],
    sigma_min: &[f64],
    shape: &Anneal,
    rng: &mut SplitMix64,
    key: &(dyn Fn(&[f64]) -> Vec<i64> + Sync),
) -> Annealed {
    let diffuse = |x: &mut Vec<f64>, sd: &[f64], rng: &mut SplitMix64| {
        for (k, &d) in dims.iter().enumerate() {
            x[d] += sd[k] * rng.normalish();
        }
        space.clamp(x);
    };
    // Layer 1: the start itself (so a run never ends worse than it began) and N − 1 diffused copies.
    let mut particles: Vec<Vec<f64>> = Vec::with_capacity(shape.particles);
    particles.push(start.x.to_vec());
    while particles.len() < shape.particles.max(2) {
        let mut x = start.x.to_vec();
        diffuse(&mut x, sigma, rng);
        particles.push(x);
    }
    let (mut costs, mut evaluations) = match start.cost {
        Some(c) => {
            let mut costs = Vec::with_capacity(particles.len());
            costs.push(c);
            costs.extend(evaluate(space, cost, &particles[1..]));
            (costs, particles.len() - 1)
        }
        None => (evaluate(space, cost, &particles), particles.len()),
    };
    let (mut best, mut best_cost) = (start.x.to_vec(), f64::INFINITY);
    let mut spread = sigma.to_vec();
    let mut layers = 0;
    let mut weights = Vec::new();
    loop {
        layers += 1;
        let before = best_cost;
        for (x, &c) in particles.iter().zip(&costs) {
            if c < best_cost {
                best_cost = c;
                best.clone_from(x);
            }
        }
        let beta = anneal_beta(&costs, shape.alpha);
        let cmin = costs.iter().copied().fold(f64::INFINITY, f64::min);
        weights.clear();
        weights.extend(costs.iter().map(|&c| (-beta * (c - cmin)).exp()));
        let wsum: f64 = weights.iter().sum();
        // Weighted spread of each searched parameter: the next layer's diffusion.
        for (k, &d) in dims.iter().enumerate() {
            let mean = particles
                .iter()
                .zip(&weights)
                .map(|(x, w)| w * x[d])
                .sum::<f64>()
                / wsum;
            let var = particles
                .iter()
                .zip(&weights)
                .map(|(x, w)| w * (x[d] - mean).powi(2))
                .sum::<f64>()
                / wsum;
            spread[k] = var.sqrt();
        }
        let converged = shape.min_improvement.is_some_and(|m| {
            layers > 1 && before.is_finite() && before - best_cost < m * before.abs()
        });
        if layers >= shape.layers || converged {
            break;
        }
        let sd: Vec<f64> = spread
            .iter()
            .zip(sigma_min)
            .map(|(s, m)| (s * shape.alpha.sqrt()).max(*m))
            .collect();
        let n_next = shape.particles;
        let ancestors = systematic(&weights, shape.kld.map_or(n_next, |k| k.n_max), rng);
        let mut next: Vec<Vec<f64>> = Vec::with_capacity(ancestors.len());
        // The best so far always survives unchanged (elitism keeps the run monotone).
        next.push(best.clone());
        match shape.kld {
            None => {
                for &a in ancestors.iter().take(n_next - 1) {
                    let mut x = particles[a].clone();
                    diffuse(&mut x, &sd, rng);
                    next.push(x);
                }
            }
            Some(k) => {
                // Draw the resampled particles in a random order, so that stopping early still
                // samples the whole weighted set.
                let mut order = ancestors;
                for i in (1..order.len()).rev() {
                    order.swap(i, rng.next_u64() as usize % (i + 1));
                }
                let mut bins = std::collections::HashSet::new();
                bins.insert(key(&best));
                for &a in &order {
                    if next.len() >= k.needed(bins.len()) {
                        break;
                    }
                    let mut x = particles[a].clone();
                    diffuse(&mut x, &sd, rng);
                    bins.insert(key(&x));
                    next.push(x);
                }
            }
        }
        particles = next;
        // The elite's cost is known: only the others are evaluated (the same costs as evaluating
        // all of them, one evaluation fewer per layer).
        costs = Vec::with_capacity(particles.len());
        costs.push(best_cost);
        costs.extend(evaluate(space, cost, &particles[1..]));
        evaluations += particles.len() - 1;
    }
    // The weighted mean of the last layer is often better than any single particle.
    let mut mean = best.clone();
    let wsum: f64 = weights.iter().sum();
    for &d in dims {
        mean[d] = particles
            .iter()
            .zip(&weights)
            .map(|(x, w)| w * x[d])
            .sum::<f64>()
            / wsum;
    }
    space.clamp(&mut mean);
    let mean_cost = evaluate(space, cost, std::slice::from_ref(&mean))[0];
    evaluations += 1;
    if mean_cost < best_cost {
        best = mean;
        best_cost = mean_cost;
    }
    Annealed {
        best,
        best_cost,
        spread,
        evaluations,
        layers,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn beta_makes_the_chosen_share_survive() {
        let costs: Vec<f64> = (0..200)
            .map(|i| (i as f64 * 0.37).sin().abs() + 0.01 * i as f64)
            .collect();
        let beta = anneal_beta(&costs, 0.5);
        let cmin = costs.iter().copied().fold(f64::INFINITY, f64::min);
        let w: Vec<f64> = costs.iter().map(|c| (-beta * (c - cmin)).exp()).collect();
        let s: f64 = w.iter().sum();
        let s2: f64 = w.iter().map(|v| v * v).sum();
        assert!((s * s / (200.0 * s2) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn kld_needs_more_particles_for_more_bins_within_the_clamp() {
        let k = Kld {
            epsilon: 0.05,
            z: 2.33,
            n_min: 20,
            n_max: 400,
            bin_m: 0.05,
        };
        assert_eq!(k.needed(1), 20);
        assert!(k.needed(10) < k.needed(40));
        assert_eq!(k.needed(10_000), 400);
        // Fox's formula at k = 10, ε = 0.05, z = 2.33: 9/0.1 · (1 − 2/81 + √(2/81)·2.33)³ ≈ 217.2.
        assert_eq!(k.needed(10), 218);
    }

    #[test]
    fn systematic_resampling_follows_the_weights() {
        let mut rng = SplitMix64::new(3);
        let idx = systematic(&[0.0, 3.0, 1.0, 0.0], 400, &mut rng);
        let ones = idx.iter().filter(|&&i| i == 1).count();
        assert!((299..=301).contains(&ones), "{ones}");
        assert!(idx.iter().all(|&i| i == 1 || i == 2));
    }
}
