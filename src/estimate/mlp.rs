//! A one-hidden-layer network as MATLAB's `fitnet` builds it: `tanh` hidden units, a linear
//! output layer, inputs and targets mapped to `[-1, 1]` row by row (`mapminmax`), rows that
//! never change dropped (`removeconstantrows`).

use serde::{Deserialize, Serialize};

/// Per-row linear maps of values to `[-1, 1]` (MATLAB's `mapminmax` after
/// `removeconstantrows`): `y = 2 (x - min) / (max - min) - 1`. A row whose range is zero is
/// constant: as an input it is ignored, as an output it is its value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MinMax {
    /// Smallest value of each row in the data the map was fitted to.
    pub min: Vec<f64>,
    /// Largest value of each row.
    pub max: Vec<f64>,
}

impl MinMax {
    /// The map of `rows`-long vectors fitted to `samples`.
    pub fn fit<'a>(rows: usize, samples: impl IntoIterator<Item = &'a [f64]>) -> Self {
        let mut min = vec![f64::INFINITY; rows];
        let mut max = vec![f64::NEG_INFINITY; rows];
        for s in samples {
            for (k, &v) in s.iter().enumerate() {
                min[k] = min[k].min(v);
                max[k] = max[k].max(v);
            }
        }
        for k in 0..rows {
            if !min[k].is_finite() {
                (min[k], max[k]) = (0.0, 0.0);
            }
        }
        Self { min, max }
    }

    /// Whether row `k` never changed (dropped as an input).
    pub fn constant(&self, k: usize) -> bool {
        self.max[k] <= self.min[k]
    }

    /// `x` mapped to `[-1, 1]` (0 for a constant row).
    pub fn apply(&self, k: usize, x: f64) -> f64 {
        if self.constant(k) {
            0.0
        } else {
            2.0 * (x - self.min[k]) / (self.max[k] - self.min[k]) - 1.0
        }
    }

    /// A mapped value back in the row's units.
    pub fn reverse(&self, k: usize, y: f64) -> f64 {
        if self.constant(k) {
            self.min[k]
        } else {
            (y + 1.0) * (self.max[k] - self.min[k]) / 2.0 + self.min[k]
        }
    }

    /// `d reverse / d y` for row `k`: how a mapped unit scales back.
    pub fn gain(&self, k: usize) -> f64 {
        if self.constant(k) {
            0.0
        } else {
            (self.max[k] - self.min[k]) / 2.0
        }
    }
}

/// A trained network with its input and output maps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    /// Input map.
    pub input: MinMax,
    /// Output map.
    pub output: MinMax,
    /// Hidden units.
    pub hidden: usize,
    /// The weights: hidden weights (`hidden x inputs`, row-major), hidden biases, output
    /// weights (`outputs x hidden`), output biases.
    pub weights: Vec<f64>,
}

impl Mlp {
    /// Number of inputs.
    pub fn inputs(&self) -> usize {
        self.input.min.len()
    }

    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.output.min.len()
    }

    /// Number of weights for these sizes.
    pub fn weight_count(inputs: usize, hidden: usize, outputs: usize) -> usize {
        hidden * inputs + hidden + outputs * hidden + outputs
    }

    /// Evaluates the network on `x`, writing the outputs (in their units) to `y`; `scratch`
    /// holds the normalised inputs and the hidden activations (resized once, then reused).
    ///
    /// # Panics
    /// If `x` or `y` do not have the network's sizes.
    pub fn eval(&self, x: &[f64], y: &mut [f64], scratch: &mut Vec<f64>) {
        let (r, h, o) = (self.inputs(), self.hidden, self.outputs());
        assert!(x.len() == r && y.len() == o, "network sizes");
        scratch.resize(r + h, 0.0);
        let (xn, a) = scratch.split_at_mut(r);
        for (k, v) in xn.iter_mut().enumerate() {
            *v = self.input.apply(k, x[k]);
        }
        let w = &self.weights;
        let (w1, rest) = w.split_at(h * r);
        let (b1, rest) = rest.split_at(h);
        let (w2, b2) = rest.split_at(o * h);
        for j in 0..h {
            let s: f64 = w1[j * r..(j + 1) * r]
                .iter()
                .zip(xn.iter())
                .map(|(w, x)| w * x)
                .sum();
            a[j] = (s + b1[j]).tanh();
        }
        for (k, out) in y.iter_mut().enumerate() {
            let s: f64 = w2[k * h..(k + 1) * h]
                .iter()
                .zip(a.iter())
                .map(|(w, a)| w * a)
                .sum();
            *out = self.output.reverse(k, s + b2[k]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minmax_maps_the_range_onto_minus_one_to_one_and_back() {
        let s = [vec![1.0, 5.0, 2.0], vec![3.0, 5.0, -2.0]];
        let m = MinMax::fit(3, s.iter().map(|v| v.as_slice()));
        assert_eq!(
            (m.apply(0, 1.0), m.apply(0, 3.0), m.apply(0, 2.0)),
            (-1.0, 1.0, 0.0)
        );
        assert!(m.constant(1) && !m.constant(2));
        assert_eq!((m.apply(1, 9.0), m.reverse(1, 0.3)), (0.0, 5.0));
        assert_eq!(m.reverse(2, m.apply(2, 0.5)), 0.5);
        assert_eq!(m.gain(2), 2.0);
    }

    #[test]
    fn a_hand_set_network_computes_tanh_then_linear() {
        // One input in [0, 2], two hidden units, one output in [0, 10].
        let net = Mlp {
            input: MinMax {
                min: vec![0.0],
                max: vec![2.0],
            },
            output: MinMax {
                min: vec![0.0],
                max: vec![10.0],
            },
            hidden: 2,
            weights: vec![1.0, -2.0, 0.5, 0.0, 1.0, 1.0, 0.25],
        };
        let (mut y, mut s) = ([0.0], Vec::new());
        net.eval(&[1.5], &mut y, &mut s);
        let xn: f64 = 0.5;
        let yn = (xn + 0.5).tanh() + (-2.0 * xn).tanh() + 0.25;
        assert!((y[0] - (yn + 1.0) * 5.0).abs() < 1e-12);
    }
}
