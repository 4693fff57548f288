//! Levenberg-Marquardt training as MATLAB's `trainlm` does it, with `dividerand`'s random
//! division and `initnw`'s Nguyen-Widrow initialisation (shared/reference/estimation.md).
//!
//! The semantics follow MATLAB R2017's code: performance is the mean squared error in the
//! targets' own units (after reversing the output map), `J'J` and `J'e` are divided by the
//! number of error terms, the gradient is `2 |J'e| / N`; each epoch tries
//! `dw = (J'J + mu I)^-1 J'e` and multiplies `mu` by 10 until the training error falls (then
//! `mu` times 0.1, floored at 1e-20); training stops at `epochs`, at `min_grad`, when `mu`
//! passes `mu_max`, or after `max_fail` epochs in a row without a better validation error
//! (`val_fail >= max_fail`), and returns the weights of the best validation error.

use super::mlp::{MinMax, Mlp};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Training samples: input and target vectors of fixed sizes, stored flat.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Samples {
    /// Length of each input vector.
    pub inputs: usize,
    /// Length of each target vector.
    pub outputs: usize,
    x: Vec<f64>,
    t: Vec<f64>,
}

impl Samples {
    /// No samples yet, of the given sizes.
    pub fn new(inputs: usize, outputs: usize) -> Self {
        Self {
            inputs,
            outputs,
            x: Vec::new(),
            t: Vec::new(),
        }
    }

    /// Adds one sample.
    ///
    /// # Panics
    /// If the sizes are not the set's.
    pub fn push(&mut self, x: &[f64], t: &[f64]) {
        assert!(
            x.len() == self.inputs && t.len() == self.outputs,
            "sample sizes"
        );
        self.x.extend_from_slice(x);
        self.t.extend_from_slice(t);
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len() / self.outputs.max(1)
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Input `i`.
    pub fn x(&self, i: usize) -> &[f64] {
        &self.x[i * self.inputs..(i + 1) * self.inputs]
    }

    /// Target `i`.
    pub fn t(&self, i: usize) -> &[f64] {
        &self.t[i * self.outputs..(i + 1) * self.outputs]
    }
}

/// `trainlm`'s parameters and the division ratios; [`Default`] is MATLAB's defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainParams {
    /// Most epochs.
    pub epochs: usize,
    /// Stop when the training error reaches this.
    pub goal: f64,
    /// Epochs in a row without a better validation error before stopping.
    pub max_fail: usize,
    /// Stop when the gradient norm falls to this.
    pub min_grad: f64,
    /// Initial damping.
    pub mu: f64,
    /// Damping factor after a successful step.
    pub mu_dec: f64,
    /// Damping factor after a failed step.
    pub mu_inc: f64,
    /// Stop when the damping passes this.
    pub mu_max: f64,
    /// Fraction of samples for validation.
    pub val_ratio: f64,
    /// Fraction of samples for the (reported, never used) test set.
    pub test_ratio: f64,
    /// Measure errors on the targets mapped to `[-1, 1]` rather than in their units (not
    /// MATLAB's default): every output then counts alike, whatever its units.
    #[serde(default)]
    pub normalized: bool,
}

impl Default for TrainParams {
    fn default() -> Self {
        Self {
            epochs: 1000,
            goal: 0.0,
            max_fail: 6,
            min_grad: 1e-7,
            mu: 1e-3,
            mu_dec: 0.1,
            mu_inc: 10.0,
            mu_max: 1e10,
            val_ratio: 0.15,
            test_ratio: 0.15,
            normalized: false,
        }
    }
}

/// Why training stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stop {
    /// The epoch limit.
    Epochs,
    /// The training error reached the goal.
    Goal,
    /// The gradient fell to `min_grad`.
    MinGrad,
    /// The damping passed `mu_max`.
    MuMax,
    /// `max_fail` epochs without a better validation error.
    ValidationStop,
}

/// What one training run did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// Hidden units.
    pub hidden: usize,
    /// Epochs run.
    pub epochs: usize,
    /// Why it stopped.
    pub stop: Stop,
    /// Epoch of the returned (best validation) weights.
    pub best_epoch: usize,
    /// Mean squared errors of the returned weights on the three subsets (target units,
    /// whatever the training measured).
    pub train_mse: f64,
    /// Validation error.
    pub val_mse: f64,
    /// Test error (NaN with no test samples).
    pub test_mse: f64,
}

/// `dividerand`: a random permutation cut into training, validation and test index sets
/// (`round(ratio * n)` each for validation and test), each returned sorted.
pub fn divide_rand(
    n: usize,
    val_ratio: f64,
    test_ratio: f64,
    rng: &mut impl Rng,
) -> [Vec<usize>; 3] {
    let mut p: Vec<usize> = (0..n).collect();
    // Fisher-Yates.
    for i in (1..n).rev() {
        p.swap(i, rng.random_range(0..=i));
    }
    let nv = (val_ratio * n as f64).round() as usize;
    let nt = ((test_ratio * n as f64).round() as usize).min(n - nv.min(n));
    let nv = nv.min(n);
    let mut val = p[..nv].to_vec();
    let mut test = p[nv..nv + nt].to_vec();
    let mut train = p[nv + nt..].to_vec();
    val.sort_unstable();
    test.sort_unstable();
    train.sort_unstable();
    [train, val, test]
}

/// `initnw`: Nguyen-Widrow hidden weights for inputs already in `[-1, 1]` (constant inputs
/// get weight 0), uniform `[-1, 1]` output weights.
pub fn nguyen_widrow(
    inputs: &MinMax,
    hidden: usize,
    outputs: usize,
    rng: &mut impl Rng,
) -> Vec<f64> {
    let r = inputs.min.len();
    let live: Vec<usize> = (0..r).filter(|&k| !inputs.constant(k)).collect();
    let mut w = vec![0.0; Mlp::weight_count(r, hidden, outputs)];
    let mag = 0.7 * (hidden as f64).powf(1.0 / live.len().max(1) as f64);
    // tansig's active input range is [-2, 2]: the spread maps [-1, 1] onto it.
    let active = 2.0;
    for j in 0..hidden {
        let dir: Vec<f64> = live.iter().map(|_| rng.random_range(-1.0..=1.0)).collect();
        let norm = dir.iter().map(|d| d * d).sum::<f64>().sqrt().max(1e-300);
        for (&k, d) in live.iter().zip(&dir) {
            w[j * r + k] = active * mag * d / norm;
        }
        let first = live.first().map_or(0.0, |&k| w[j * r + k]);
        let spread = if hidden == 1 {
            0.0
        } else {
            -1.0 + 2.0 * j as f64 / (hidden - 1) as f64
        };
        w[hidden * r + j] = active * mag * spread * if first < 0.0 { -1.0 } else { 1.0 };
    }
    for v in &mut w[hidden * r + hidden..] {
        *v = rng.random_range(-1.0..=1.0);
    }
    w
}

/// Error sums of a network over some samples, with `J'J` and `J'e` when asked.
struct Sums {
    sse: f64,
    terms: usize,
    jj: DMatrix<f64>,
    je: DVector<f64>,
}

/// Evaluates `net` on the samples `idx`; with `jacobian`, accumulates `J'J` and `J'e` with
/// `J = d y / d w` in target units (in mapped units when `normalized`).
fn sums(net: &Mlp, s: &Samples, idx: &[usize], jacobian: bool, normalized: bool) -> Sums {
    let (r, h, o) = (net.inputs(), net.hidden, net.outputs());
    let p = net.weights.len();
    let mut out = Sums {
        sse: 0.0,
        terms: 0,
        jj: DMatrix::zeros(if jacobian { p } else { 0 }, if jacobian { p } else { 0 }),
        je: DVector::zeros(if jacobian { p } else { 0 }),
    };
    let (mut xn, mut a, mut g) = (vec![0.0; r], vec![0.0; h], vec![0.0; p]);
    let w = &net.weights;
    let (w1, rest) = w.split_at(h * r);
    let (b1, rest) = rest.split_at(h);
    let (w2, b2) = rest.split_at(o * h);
    for &i in idx {
        let (x, t) = (s.x(i), s.t(i));
        for k in 0..r {
            xn[k] = net.input.apply(k, x[k]);
        }
        for j in 0..h {
            let z: f64 = (0..r).map(|k| w1[j * r + k] * xn[k]).sum::<f64>() + b1[j];
            a[j] = z.tanh();
        }
        for k in 0..o {
            let yn: f64 = (0..h).map(|j| w2[k * h + j] * a[j]).sum::<f64>() + b2[k];
            let e = if normalized {
                net.output.apply(k, t[k]) - yn
            } else {
                t[k] - net.output.reverse(k, yn)
            };
            out.sse += e * e;
            out.terms += 1;
            if !jacobian {
                continue;
            }
            let gain = if normalized { 1.0 } else { net.output.gain(k) };
            g.fill(0.0);
            for j in 0..h {
                let d = gain * w2[k * h + j] * (1.0 - a[j] * a[j]);
                for m in 0..r {
                    g[j * r + m] = d * xn[m];
                }
                g[h * r + j] = d;
                g[h * r + h + k * h + j] = gain * a[j];
            }
            g[h * r + h + o * h + k] = gain;
            // Only the upper triangle; mirrored once at the end.
            for u in 0..p {
                let gu = g[u];
                if gu == 0.0 {
                    continue;
                }
                out.je[u] += gu * e;
                for (v, gv) in g.iter().enumerate().skip(u) {
                    out.jj[(u, v)] += gu * gv;
                }
            }
        }
    }
    if jacobian {
        for u in 0..p {
            for v in 0..u {
                out.jj[(u, v)] = out.jj[(v, u)];
            }
        }
    }
    out
}

fn mse(net: &Mlp, s: &Samples, idx: &[usize], normalized: bool) -> f64 {
    if idx.is_empty() {
        return f64::NAN;
    }
    let r = sums(net, s, idx, false, normalized);
    r.sse / r.terms.max(1) as f64
}

/// Trains a network with `hidden` units on `samples`: maps fitted to all samples, a fresh
/// random division and Nguyen-Widrow start from `rng`, then `trainlm`.
///
/// # Panics
/// If there are fewer than three samples.
pub fn train(
    samples: &Samples,
    hidden: usize,
    params: &TrainParams,
    rng: &mut impl Rng,
) -> (Mlp, TrainReport) {
    let n = samples.len();
    assert!(n >= 3, "training needs at least three samples");
    let input = MinMax::fit(samples.inputs, (0..n).map(|i| samples.x(i)));
    let output = MinMax::fit(samples.outputs, (0..n).map(|i| samples.t(i)));
    let [train, val, test] = divide_rand(n, params.val_ratio, params.test_ratio, rng);
    let weights = nguyen_widrow(&input, hidden, samples.outputs, rng);
    let mut net = Mlp {
        input,
        output,
        hidden,
        weights,
    };
    let p = net.weights.len();
    let mut mu = params.mu;
    let norm = params.normalized;
    let mut cur = sums(&net, samples, &train, true, norm);
    let mut perf = cur.sse / cur.terms as f64;
    let mut vperf = mse(&net, samples, &val, norm);
    let mut best = (net.weights.clone(), perf, vperf, 0usize);
    let mut val_fail = 0;
    let mut epoch = 0;
    let stop = loop {
        let ne = cur.terms as f64;
        let gradient = 2.0 * cur.je.norm() / ne;
        if perf <= params.goal {
            break Stop::Goal;
        }
        if epoch == params.epochs {
            break Stop::Epochs;
        }
        if gradient <= params.min_grad {
            break Stop::MinGrad;
        }
        if mu >= params.mu_max {
            break Stop::MuMax;
        }
        if !val.is_empty() && val_fail >= params.max_fail {
            break Stop::ValidationStop;
        }
        let je = &cur.je / ne;
        let jj = &cur.jj / ne;
        let old = net.weights.clone();
        loop {
            if mu > params.mu_max {
                break;
            }
            let step = (&jj + DMatrix::identity(p, p) * mu)
                .cholesky()
                .map(|c| c.solve(&je));
            if let Some(dw) = step {
                for (w, (o, d)) in net.weights.iter_mut().zip(old.iter().zip(dw.iter())) {
                    *w = o + d;
                }
                let perf2 = mse(&net, samples, &train, norm);
                if perf2 < perf {
                    mu = (mu * params.mu_dec).max(1e-20);
                    break;
                }
            }
            net.weights.copy_from_slice(&old);
            mu *= params.mu_inc;
        }
        cur = sums(&net, samples, &train, true, norm);
        perf = cur.sse / cur.terms as f64;
        vperf = mse(&net, samples, &val, norm);
        epoch += 1;
        if val.is_empty() {
            // No validation set: the best network is the best on the training set.
            if perf < best.1 {
                best = (net.weights.clone(), perf, vperf, epoch);
            }
        } else if vperf < best.2 {
            best = (net.weights.clone(), perf, vperf, epoch);
            val_fail = 0;
        } else if vperf > best.2 {
            val_fail += 1;
        }
    };
    net.weights = best.0;
    let report = TrainReport {
        hidden,
        epochs: epoch,
        stop,
        best_epoch: best.3,
        train_mse: mse(&net, samples, &train, false),
        val_mse: mse(&net, samples, &val, false),
        test_mse: mse(&net, samples, &test, false),
    };
    (net, report)
}

/// The paper's search: for each hidden size, `restarts` trainings (each with its own division
/// and start), keeping the network of the lowest validation error. Runs on `threads` threads;
/// the result depends only on `seed`. Returns the best network and every run's report.
pub fn train_best(
    samples: &Samples,
    hidden: std::ops::RangeInclusive<usize>,
    restarts: usize,
    params: &TrainParams,
    seed: u64,
    threads: usize,
    progress: &(dyn Fn() + Sync),
) -> (Mlp, Vec<TrainReport>) {
    let jobs: Vec<(usize, usize)> = hidden
        .flat_map(|h| (0..restarts.max(1)).map(move |k| (h, k)))
        .collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&(h, k)) = jobs.get(i) else { break };
                    let mut rng = ChaCha8Rng::seed_from_u64(
                        seed ^ (h as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (k as u64) << 32,
                    );
                    let r = train(samples, h, params, &mut rng);
                    results.lock().expect("no panics while held").push((i, r));
                    progress();
                }
            });
        }
    });
    let mut results = results.into_inner().expect("no panics while held");
    results.sort_by_key(|(i, _)| *i);
    let best = results
        .iter()
        .min_by(|a, b| a.1.1.val_mse.total_cmp(&b.1.1.val_mse))
        .map(|(_, (net, _))| net.clone())
        .expect("at least one job");
    (best, results.into_iter().map(|(_, (_, r))| r).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn division_has_matlabs_sizes_and_covers_every_sample_once() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let [a, b, c] = divide_rand(147, 0.15, 0.15, &mut rng);
        assert_eq!((a.len(), b.len(), c.len()), (103, 22, 22));
        let mut all: Vec<usize> = a.iter().chain(&b).chain(&c).copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..147).collect::<Vec<_>>());
    }

    #[test]
    fn nguyen_widrow_rows_have_the_magnitude_and_spread_biases() {
        let m = MinMax {
            min: vec![0.0, 0.0, 5.0],
            max: vec![1.0, 1.0, 5.0],
        };
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (h, r) = (4, 3);
        let w = nguyen_widrow(&m, h, 1, &mut rng);
        let mag = 2.0 * 0.7 * 4f64.powf(1.0 / 2.0);
        for j in 0..h {
            let row = &w[j * r..(j + 1) * r];
            assert_eq!(row[2], 0.0, "constant input");
            assert!(((row[0].powi(2) + row[1].powi(2)).sqrt() - mag).abs() < 1e-12);
            let spread = -1.0 + 2.0 * j as f64 / 3.0;
            assert!((w[h * r + j].abs() - mag * spread.abs()).abs() < 1e-12);
        }
    }

    #[test]
    fn jacobian_sums_match_finite_differences_of_the_error() {
        let s = bowl(40, 8);
        let input = MinMax::fit(2, (0..s.len()).map(|i| s.x(i)));
        let output = MinMax::fit(2, (0..s.len()).map(|i| s.t(i)));
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let weights = nguyen_widrow(&input, 3, 2, &mut rng);
        let mut net = Mlp {
            input,
            output,
            hidden: 3,
            weights,
        };
        let idx: Vec<usize> = (0..s.len()).collect();
        let at = sums(&net, &s, &idx, true, false);
        for u in 0..net.weights.len() {
            let w0 = net.weights[u];
            let h = 1e-6;
            net.weights[u] = w0 + h;
            let up = sums(&net, &s, &idx, false, false).sse;
            net.weights[u] = w0 - h;
            let down = sums(&net, &s, &idx, false, false).sse;
            net.weights[u] = w0;
            // d SSE / d w = -2 J'e.
            let fd = (up - down) / (2.0 * h);
            assert!(
                (fd + 2.0 * at.je[u]).abs() < 1e-5 * (1.0 + fd.abs()),
                "weight {u}: {fd} vs {}",
                -2.0 * at.je[u]
            );
        }
        // J'J is symmetric positive semi-definite.
        assert!((&at.jj - at.jj.transpose()).norm() == 0.0);
    }

    /// A smooth function of two inputs that a few tanh units can fit.
    fn bowl(n: usize, seed: u64) -> Samples {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut s = Samples::new(2, 2);
        for _ in 0..n {
            let (a, b): (f64, f64) = (rng.random_range(-2.0..2.0), rng.random_range(0.0..3.0));
            s.push(&[a, b], &[(a * 0.8).sin() * b, 0.3 * a * a - b]);
        }
        s
    }

    #[test]
    fn trainlm_fits_a_smooth_function_and_generalises() {
        let s = bowl(300, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (net, rep) = train(&s, 6, &TrainParams::default(), &mut rng);
        assert!(rep.train_mse < 1e-4, "{rep:?}");
        // Fresh points the training never saw.
        let fresh = bowl(200, 99);
        let (mut y, mut sc) = ([0.0; 2], Vec::new());
        let mut sse = 0.0;
        for i in 0..fresh.len() {
            net.eval(fresh.x(i), &mut y, &mut sc);
            sse += (y[0] - fresh.t(i)[0]).powi(2) + (y[1] - fresh.t(i)[1]).powi(2);
        }
        assert!(sse / 400.0 < 1e-3, "fresh mse {}", sse / 400.0);
        // The reported errors are those of the returned weights.
        let val = &divide_rand(300, 0.15, 0.15, &mut ChaCha8Rng::seed_from_u64(4))[1];
        assert!((rep.val_mse - mse(&net, &s, val, false)).abs() < 1e-15);
    }

    #[test]
    fn the_search_is_deterministic_for_a_seed_and_keeps_the_best_validation() {
        let s = bowl(120, 5);
        let p = TrainParams {
            epochs: 50,
            ..TrainParams::default()
        };
        let run = |threads| train_best(&s, 1..=3, 2, &p, 7, threads, &|| {});
        let (a, ra) = run(1);
        let (b, rb) = run(2);
        assert_eq!(a, b);
        assert_eq!(ra, rb);
        assert_eq!(ra.len(), 6);
        let best = ra.iter().map(|r| r.val_mse).fold(f64::INFINITY, f64::min);
        assert!(ra.iter().any(|r| r.val_mse == best && r.hidden == a.hidden));
    }
}
