//! Squeeze-subspace identification (Proposition 2; Figs. 2, 3, 15): under motion control only,
//! a kinematically infeasible set point `x_des` settles at `x*` with `Aᵀ K_p (x* − x_des) = 0`
//! (eq. (15)), so every steady-state error `g = K_p (x* − x_des)` lies in `N(Aᵀ)`. Collecting
//! them from random set points and taking an SVD estimates `N(Aᵀ)` without knowing the grasp.

use nalgebra::{DMatrix, DVector};

/// The default relative threshold on singular values: a direction counts as identified when
/// its singular value is at least this fraction of the largest. The steady states of
/// different experiments sit at slightly different load angles `θ*`, so each `g` lies in a
/// slightly rotated `N(A(θ*)ᵀ)`: the extra singular values are of the order of the rotation
/// (a few percent of the dominant ones for set points perturbed by millimetres), not zero.
pub const RELATIVE_THRESHOLD: f64 = 0.1;

/// Collects steady-state errors and estimates the squeeze subspace from them.
#[derive(Clone, Debug, Default)]
pub struct SqueezeIdentifier {
    columns: Vec<DVector<f64>>,
}

impl SqueezeIdentifier {
    /// An identifier with no experiments yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one experiment's stacked steady-state error `K_p (x* − x_des)`.
    pub fn add(&mut self, g: DVector<f64>) {
        self.columns.push(g);
    }

    /// Number of experiments so far.
    pub fn experiments(&self) -> usize {
        self.columns.len()
    }

    fn matrix(&self) -> DMatrix<f64> {
        DMatrix::from_columns(&self.columns)
    }

    /// Singular values of `[g_1 … g_k]`, largest first.
    pub fn singular_values(&self) -> Vec<f64> {
        if self.columns.is_empty() {
            return Vec::new();
        }
        let mut s: Vec<f64> = self.matrix().svd(false, false).singular_values.iter().copied().collect();
        s.sort_by(|a, b| b.total_cmp(a));
        s
    }

    /// The number of singular values at least `relative` times the largest.
    pub fn dimension(&self, relative: f64) -> usize {
        let s = self.singular_values();
        let top = s.first().copied().unwrap_or(0.0);
        s.iter().filter(|&&v| top > 0.0 && v >= relative * top).count()
    }

    /// An orthonormal basis (columns) of the estimated squeeze subspace: the left singular
    /// vectors whose singular values pass the threshold.
    pub fn basis(&self, relative: f64) -> DMatrix<f64> {
        let d = self.dimension(relative);
        if d == 0 {
            return DMatrix::zeros(self.columns.first().map_or(0, |c| c.len()), 0);
        }
        let svd = self.matrix().svd(true, false);
        let u = svd.u.expect("u requested");
        let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
        order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
        let cols: Vec<_> = order[..d].iter().map(|&j| u.column(j).into_owned()).collect();
        DMatrix::from_columns(&cols)
    }
}

/// Principal angles [rad] between the column spaces of `a` and `b` (orthonormalized first),
/// smallest first; as many as the smaller dimension.
pub fn principal_angles(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Vec<f64> {
    if a.ncols() == 0 || b.ncols() == 0 {
        return Vec::new();
    }
    let qa = a.clone().qr().q();
    let qb = b.clone().qr().q();
    let mut s: Vec<f64> = (qa.transpose() * qb).svd(false, false).singular_values.iter().copied().collect();
    s.sort_by(|x, y| y.total_cmp(x));
    s.into_iter().map(|c| c.clamp(-1.0, 1.0).acos()).collect()
}

/// Projects a rough set point `guess` (stacked) on the identified subspace spanned by the
/// orthonormal columns of `basis`: the nearest kinematically consistent squeeze, found without
/// the grasp geometry (paper §III-B.2).
pub fn project_on_basis(basis: &DMatrix<f64>, guess: &DVector<f64>) -> DVector<f64> {
    basis * (basis.transpose() * guess)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_subspace_and_its_angles() {
        // A 2-D subspace of R⁴ and samples drawn from it plus a tiny out-of-plane part.
        let basis = DMatrix::from_column_slice(4, 2, &[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0]);
        let mut id = SqueezeIdentifier::new();
        for k in 0..10 {
            let a = (k as f64 * 0.7).sin();
            let b = (k as f64 * 1.3).cos();
            let mut g = &basis * DVector::from_vec(vec![a, b]);
            g[3] += 1e-4 * a;
            id.add(g);
        }
        assert_eq!(id.dimension(RELATIVE_THRESHOLD), 2);
        let est = id.basis(RELATIVE_THRESHOLD);
        let angles = principal_angles(&est, &basis);
        assert_eq!(angles.len(), 2);
        assert!(angles[1] < 1e-3, "{angles:?}");
        let ortho = DMatrix::from_column_slice(4, 1, &[0.0, 0.0, 0.0, 1.0]);
        assert!((principal_angles(&ortho, &basis)[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let p = project_on_basis(&est, &DVector::from_vec(vec![1.0, 2.0, 0.0, 5.0]));
        assert!(p[3].abs() < 1e-3 && (p[0] - 1.0).abs() < 1e-3 && (p[1] - 1.0).abs() < 1e-3, "{p}");
    }
}
