//! Radial-basis-function network `y = sum_j theta_j Phi_j(x)` with Gaussian units
//! `Phi_j(x) = exp(-|x - c_j|^2 / (2 b_j^2))` (Tao et al. 2025, eqs. 33-35).
//!
//! Why input scaling: the observer's inputs `[e, e', e'']` are in m, m/s and m/s^2 and
//! differ by orders of magnitude; a Gaussian on the raw vector would see only the largest
//! component. Each input is divided by a scale (`x_n = x / scale`) and centres and widths
//! live in that normalised space, so one width means "the same fraction of the expected
//! range" on every axis.
//!
//! The network holds only the structure (centres, widths, scales); the weights `theta`
//! belong to whoever adapts them ([`crate::nndo::Observer`]). Evaluation writes into a
//! caller's buffer and never allocates (it runs in the 2 ms loop).

/// A Gaussian RBF network over normalised inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct RbfNetwork {
    dim: usize,
    scales: Vec<f64>,
    centres: Vec<f64>,
    widths: Vec<f64>,
}

impl RbfNetwork {
    /// A network from explicit centres (each of length `scales.len()`, normalised units)
    /// and one width per centre. Panics on inconsistent lengths (a programming error; the
    /// gains-file path validates first).
    pub fn new(scales: Vec<f64>, centres: Vec<Vec<f64>>, widths: Vec<f64>) -> Self {
        let dim = scales.len();
        assert_eq!(centres.len(), widths.len(), "one width per centre");
        assert!(centres.iter().all(|c| c.len() == dim), "centre dimension");
        Self {
            dim,
            scales,
            centres: centres.into_iter().flatten().collect(),
            widths,
        }
    }

    /// A full grid: `per_axis` centres per input, evenly spaced on `[-1, 1]` (normalised;
    /// one centre at 0 for `per_axis = 1`), all of width `width`. `per_axis^dim` neurons.
    pub fn grid(scales: Vec<f64>, per_axis: usize, width: f64) -> Self {
        let dim = scales.len();
        let axis: Vec<f64> = if per_axis <= 1 {
            vec![0.0]
        } else {
            (0..per_axis)
                .map(|i| -1.0 + 2.0 * i as f64 / (per_axis - 1) as f64)
                .collect()
        };
        let n = axis.len().pow(dim as u32);
        let mut centres = Vec::with_capacity(n);
        for mut k in 0..n {
            let mut c = vec![0.0; dim];
            for v in c.iter_mut() {
                *v = axis[k % axis.len()];
                k /= axis.len();
            }
            centres.push(c);
        }
        Self::new(scales, centres, vec![width; n])
    }

    /// Number of hidden neurons.
    pub fn len(&self) -> usize {
        self.widths.len()
    }

    /// True without neurons.
    pub fn is_empty(&self) -> bool {
        self.widths.is_empty()
    }

    /// Input dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Centre `j` in normalised units.
    pub fn centre(&self, j: usize) -> &[f64] {
        &self.centres[j * self.dim..(j + 1) * self.dim]
    }

    /// Writes `Phi_j(x)` for every neuron into `out` (`out.len() == self.len()`).
    pub fn activations(&self, x: &[f64], out: &mut [f64]) {
        debug_assert_eq!(x.len(), self.dim);
        debug_assert_eq!(out.len(), self.len());
        for (j, o) in out.iter_mut().enumerate() {
            let c = self.centre(j);
            let mut d2 = 0.0;
            for i in 0..self.dim {
                let d = x[i] / self.scales[i] - c[i];
                d2 += d * d;
            }
            let b = self.widths[j];
            *o = (-d2 / (2.0 * b * b)).exp();
        }
    }

    /// `sum_j theta_j phi_j`.
    pub fn output(theta: &[f64], phi: &[f64]) -> f64 {
        theta.iter().zip(phi).map(|(t, p)| t * p).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_has_the_expected_centres_and_values() {
        let net = RbfNetwork::grid(vec![0.2, 0.5, 5.0], 3, 1.0);
        assert_eq!(net.len(), 27);
        assert_eq!(net.centre(0), &[-1.0, -1.0, -1.0]);
        assert_eq!(net.centre(13), &[0.0, 0.0, 0.0]);
        let mut phi = vec![0.0; 27];
        net.activations(&[0.0, 0.0, 0.0], &mut phi);
        assert_eq!(phi[13], 1.0);
        // A neighbour at normalised distance 1: exp(-1/2).
        assert!((phi[12] - (-0.5f64).exp()).abs() < 1e-15);
        // x = scale on the first axis sits on the centre (1, 0, 0).
        net.activations(&[0.2, 0.0, 0.0], &mut phi);
        assert_eq!(phi[14], 1.0);
        let norm2: f64 = {
            net.activations(&[0.0; 3], &mut phi);
            phi.iter().map(|p| p * p).sum()
        };
        let expect = 1.0 + 6.0 * (-1f64).exp() + 12.0 * (-2f64).exp() + 8.0 * (-3f64).exp();
        assert!((norm2 - expect).abs() < 1e-12);
    }
}
