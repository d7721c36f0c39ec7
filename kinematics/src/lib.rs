//! Rigid-grasp kinematics of the paper (§II, eqs. (2)–(8)), with the corrections of
//! docs/DESIGN.md, "Corrections to the paper": `Ȧ_i` carries the factor `θ̇` (eq. (6)), eq. (5)'s left side is `ẍ_i`, and the
//! attachment `r_i` is given in the **load** frame.
//!
//! Everything here is geometry: no mass, no force law. The plant (dynamics), the controllers
//! (a robot's own desired position, the centralized baseline) and the reports (squeeze
//! component, contact angle) share it, so this is its own crate: `plant` and `controllers` must
//! never depend on each other (docs/DESIGN.md, "The layout").
//!
//! Conventions: a planar pose or velocity is `(θ, x, y)`, orientation first (the paper's
//! convention); a planar wrench is `(torque, fx, fy)`. Robot `i` is attached at `r_i`, a vector
//! in the load frame pointing **from the robot to the load centre**, so its inward contact
//! normal is `R(θ) r̂_i`.

use nalgebra::{DMatrix, Matrix2, Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// A planar pose, velocity or wrench, orientation first: `(θ, x, y)` or `(τ, fx, fy)`.
pub type Planar = Vector3<f64>;

/// How a robot holds the load: which components of its wrench and motion are coupled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ContactModel {
    /// Force-only contact, 2 DOF per robot (the paper's simulation, Fig. 3); `A_i` is the
    /// 2×3 lower block of eq. (4) and `dim N(Aᵀ) = 2N − 3`.
    #[default]
    Point,
    /// Rigid grasp, 3 DOF per robot (a full planar wrench); `A_i` is eq. (4) whole and
    /// `dim N(Aᵀ) = 3N − 3`.
    Rigid,
}

impl ContactModel {
    /// Number of coupled degrees of freedom per robot (rows of `A_i`).
    pub const fn dof(self) -> usize {
        match self {
            ContactModel::Point => 2,
            ContactModel::Rigid => 3,
        }
    }

    /// Index of the first coupled component of a planar vector `(θ, x, y)`.
    pub const fn first_axis(self) -> usize {
        3 - self.dof()
    }

    /// Diagonal mask of the coupled components: `(0, 1, 1)` for a point contact (no torque
    /// is transmitted), `(1, 1, 1)` for a rigid grasp.
    pub fn mask(self) -> Planar {
        match self {
            ContactModel::Point => Vector3::new(0.0, 1.0, 1.0),
            ContactModel::Rigid => Vector3::new(1.0, 1.0, 1.0),
        }
    }

    /// The scenario-file name of this model.
    pub const fn name(self) -> &'static str {
        match self {
            ContactModel::Point => "point",
            ContactModel::Rigid => "rigid",
        }
    }
}

/// The planar rotation `R(θ)`.
#[inline]
pub fn rotation(theta: f64) -> Matrix2<f64> {
    let (s, c) = theta.sin_cos();
    Matrix2::new(c, -s, s, c)
}

/// `blockdiag(1, R(θ)) v`: turns a contact-frame planar vector (wrench or pose offset) into
/// the world frame. The torque (or angle) component is unchanged by a planar rotation.
#[inline]
pub fn to_world(theta: f64, v: &Planar) -> Planar {
    let (s, c) = theta.sin_cos();
    Vector3::new(v[0], c * v[1] - s * v[2], s * v[1] + c * v[2])
}

/// `blockdiag(1, R(θ))ᵀ v`: the inverse of [`to_world`].
#[inline]
pub fn to_contact(theta: f64, v: &Planar) -> Planar {
    let (s, c) = theta.sin_cos();
    Vector3::new(v[0], c * v[1] + s * v[2], -s * v[1] + c * v[2])
}

/// Eq. (2), with `r_i` in the load frame: the pose of robot `i`'s attachment point,
/// `φ_i(x_c) = (θ, p_c − R(θ) r_i)`.
#[inline]
pub fn attachment_pose(load: &Planar, attach_m: &Vector2<f64>) -> Planar {
    let (s, c) = load[0].sin_cos();
    Vector3::new(load[0], load[1] - (c * attach_m.x - s * attach_m.y), load[2] - (s * attach_m.x + c * attach_m.y))
}

/// Eq. (4): the Jacobian `A_i = ∂φ_i/∂x_c` from the load velocity to robot `i`'s velocity,
/// `[[1,0,0], [s r_x + c r_y, 1, 0], [−c r_x + s r_y, 0, 1]]`.
#[inline]
pub fn jacobian(theta: f64, attach_m: &Vector2<f64>) -> Matrix3<f64> {
    let (s, c) = theta.sin_cos();
    let (rx, ry) = (attach_m.x, attach_m.y);
    Matrix3::new(1.0, 0.0, 0.0, s * rx + c * ry, 1.0, 0.0, -c * rx + s * ry, 0.0, 1.0)
}

/// Eq. (6) corrected (docs/DESIGN.md, "Corrections to the paper", 1): `Ȧ_i = θ̇ · [[0,0,0], [c r_x − s r_y,0,0], [s r_x + c r_y,0,0]]`.
/// The printed eq. (6) is `∂A_i/∂θ` and lacks the factor `θ̇`; without it energy is not
/// conserved.
#[inline]
pub fn jacobian_rate(theta: f64, theta_dot: f64, attach_m: &Vector2<f64>) -> Matrix3<f64> {
    let (s, c) = theta.sin_cos();
    let (rx, ry) = (attach_m.x, attach_m.y);
    let mut m = Matrix3::zeros();
    m[(1, 0)] = theta_dot * (c * rx - s * ry);
    m[(2, 0)] = theta_dot * (s * rx + c * ry);
    m
}

/// Robot `i`'s inward contact normal in the world frame, `R(θ) r̂_i` (a unit vector pointing
/// from the robot to the load centre).
#[inline]
pub fn inward_normal(theta: f64, attach_m: &Vector2<f64>) -> Vector2<f64> {
    rotation(theta) * attach_m.normalize()
}

/// The grasp: every robot's attachment and the contact model. It knows the whole geometry, so
/// only the plant, the centralized baseline and offline analysis use it; a decentralized
/// controller knows only its own `r_i`.
#[derive(Clone, Debug, PartialEq)]
pub struct Grasp {
    /// How the robots hold the load.
    pub contact: ContactModel,
    /// `r_i` for every robot, in the load frame, from the robot to the load centre.
    pub attach_m: Vec<Vector2<f64>>,
}

/// Why a grasp cannot hold a load.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GraspDefect {
    /// Fewer than two robots.
    TooFewRobots(usize),
    /// `AᵀA` is (nearly) singular: the robots cannot control all three load coordinates, e.g.
    /// all attached at one point. Carries the reciprocal condition number found.
    Singular(f64),
}

impl Grasp {
    /// Number of robots.
    pub fn robots(&self) -> usize {
        self.attach_m.len()
    }

    /// Rows of the stacked `A`: `dof · N`.
    pub fn rows(&self) -> usize {
        self.contact.dof() * self.robots()
    }

    /// The stacked Jacobian `A = [A_1; …; A_N]` of eq. (8), `dof·N × 3`, at load angle `θ`.
    /// Offline use only (it allocates).
    pub fn stacked_jacobian(&self, theta: f64) -> DMatrix<f64> {
        let dof = self.contact.dof();
        let first = self.contact.first_axis();
        let mut a = DMatrix::zeros(self.rows(), 3);
        for (i, r) in self.attach_m.iter().enumerate() {
            let ai = jacobian(theta, r);
            for row in 0..dof {
                for col in 0..3 {
                    a[(i * dof + row, col)] = ai[(first + row, col)];
                }
            }
        }
        a
    }

    /// An orthonormal basis of the squeeze subspace `N(A(θ)ᵀ)`, `dof·N × (dof·N − 3)`.
    /// Offline use only (SVD, allocates).
    pub fn squeeze_basis(&self, theta: f64) -> DMatrix<f64> {
        let a = self.stacked_jacobian(theta);
        let n = a.nrows();
        let ata_inv = (a.transpose() * &a).try_inverse().unwrap_or_else(|| DMatrix::zeros(3, 3));
        // The orthogonal projector on N(Aᵀ) has eigenvalue 1 on it and 0 on R(A).
        let p = DMatrix::identity(n, n) - &a * ata_inv * a.transpose();
        let eig = p.symmetric_eigen();
        let cols: Vec<_> =
            (0..n).filter(|&j| eig.eigenvalues[j] > 0.5).map(|j| eig.eigenvectors.column(j).into_owned()).collect();
        DMatrix::from_columns(&cols)
    }

    /// Checks that the grasp can hold a load: at least two robots and `AᵀA` well conditioned
    /// (reciprocal condition number above 1e-9).
    pub fn check(&self) -> Result<(), GraspDefect> {
        if self.robots() < 2 {
            return Err(GraspDefect::TooFewRobots(self.robots()));
        }
        let ata = self.normal_matrix(0.0);
        let eig = ata.symmetric_eigenvalues();
        let (lo, hi) = (eig.min(), eig.max());
        let rcond = if hi > 0.0 { lo / hi } else { 0.0 };
        if rcond.is_nan() || rcond <= 1e-9 {
            return Err(GraspDefect::Singular(rcond));
        }
        Ok(())
    }

    /// `AᵀA = Σ A_iᵀ diag(mask) A_i` (3×3), O(N) and allocation-free.
    pub fn normal_matrix(&self, theta: f64) -> Matrix3<f64> {
        let d = Matrix3::from_diagonal(&self.contact.mask());
        self.attach_m.iter().fold(Matrix3::zeros(), |acc, r| {
            let a = jacobian(theta, r);
            acc + a.transpose() * d * a
        })
    }

    /// The squeeze component of the stacked force `f`: its orthogonal projection on
    /// `N(A(θ)ᵀ)`, `f_s = f − A (AᵀA)⁻¹ Aᵀ f` (docs/DESIGN.md, "Corrections to the paper", 4's projector written for the range).
    /// O(N) and allocation-free: suitable for the centralized baseline's loop.
    pub fn squeeze_component_into(&self, theta: f64, f: &[Planar], out: &mut [Planar]) {
        let mask = self.contact.mask();
        let mut atf = Vector3::zeros();
        for (r, fi) in self.attach_m.iter().zip(f) {
            atf += jacobian(theta, r).transpose() * fi.component_mul(&mask);
        }
        let y = self.normal_matrix(theta).cholesky().map(|c| c.solve(&atf)).unwrap_or_else(Vector3::zeros);
        for ((r, fi), o) in self.attach_m.iter().zip(f).zip(out.iter_mut()) {
            *o = (fi - jacobian(theta, r) * y).component_mul(&mask);
        }
    }

    /// The net wrench `Aᵀ f` that the stacked force `f` exerts on the load (about its centre,
    /// in the world frame).
    pub fn net_wrench(&self, theta: f64, f: &[Planar]) -> Planar {
        let mask = self.contact.mask();
        self.attach_m.iter().zip(f).map(|(r, fi)| jacobian(theta, r).transpose() * fi.component_mul(&mask)).sum()
    }

    /// Stacks per-robot planar vectors into one `dof·N` vector (the coupled components only).
    pub fn stack(&self, v: &[Planar]) -> nalgebra::DVector<f64> {
        let dof = self.contact.dof();
        let first = self.contact.first_axis();
        nalgebra::DVector::from_iterator(self.rows(), v.iter().flat_map(|vi| (0..dof).map(move |k| vi[first + k])))
    }

    /// The inverse of [`Grasp::stack`]: per-robot planar vectors, uncoupled components zero.
    pub fn unstack(&self, v: &nalgebra::DVector<f64>) -> Vec<Planar> {
        let dof = self.contact.dof();
        let first = self.contact.first_axis();
        (0..self.robots())
            .map(|i| {
                let mut p = Vector3::zeros();
                for k in 0..dof {
                    p[first + k] = v[i * dof + k];
                }
                p
            })
            .collect()
    }
}

/// Robots on a ring of radius `radius_m` around the load centre, the paper's layout for
/// `N = 3`: `r_k = −R_c (cos(phase + 2πk/N), sin(phase + 2πk/N))`, `k = 0 … N−1` (for three
/// robots `k = 0, 1, 2 ≡ 0, +1, −1`, the paper's robots 1, 2, 3).
pub fn ring(count: usize, radius_m: f64, phase_rad: f64) -> Vec<Vector2<f64>> {
    (0..count)
        .map(|k| {
            let a = phase_rad + 2.0 * std::f64::consts::PI * k as f64 / count as f64;
            -radius_m * Vector2::new(a.cos(), a.sin())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_grasp(contact: ContactModel, n: usize) -> Grasp {
        Grasp { contact, attach_m: ring(n, 0.1, 0.3) }
    }

    #[test]
    fn jacobian_matches_finite_differences_of_phi() {
        let r = Vector2::new(-0.07, 0.04);
        for &theta in &[0.0, 0.4, -1.3, 2.9] {
            let x = Vector3::new(theta, 0.2, -0.1);
            let a = jacobian(theta, &r);
            let h = 1e-6;
            for j in 0..3 {
                let mut dp = x;
                let mut dm = x;
                dp[j] += h;
                dm[j] -= h;
                let col = (attachment_pose(&dp, &r) - attachment_pose(&dm, &r)) / (2.0 * h);
                for i in 0..3 {
                    assert!((col[i] - a[(i, j)]).abs() < 1e-9, "A[{i},{j}] at θ={theta}");
                }
            }
        }
    }

    #[test]
    fn jacobian_rate_is_the_time_derivative_along_a_rotation() {
        let r = Vector2::new(0.05, -0.08);
        let (theta0, omega) = (0.7, -2.3);
        let h = 1e-6;
        let ad = jacobian_rate(theta0, omega, &r);
        let num = (jacobian(theta0 + omega * h, &r) - jacobian(theta0 - omega * h, &r)) / (2.0 * h);
        assert!((ad - num).abs().max() < 1e-8, "{ad} vs {num}");
        // Without θ̇ (the printed eq. (6)) the two differ whenever θ̇ ≠ 1.
        let printed = jacobian_rate(theta0, 1.0, &r);
        assert!((printed - num).abs().max() > 1e-2);
    }

    #[test]
    fn squeeze_dimension_is_2n_minus_3_for_point_and_3n_minus_3_for_rigid() {
        for n in 2..8 {
            for (contact, expect) in [(ContactModel::Point, 2 * n - 3), (ContactModel::Rigid, 3 * n - 3)] {
                let g = paper_grasp(contact, n);
                let a = g.stacked_jacobian(0.3);
                let rank = a.clone().svd(false, false).rank(1e-9);
                assert_eq!(rank, 3);
                let b = g.squeeze_basis(0.3);
                assert_eq!(b.ncols(), expect, "{contact:?} N={n}");
                assert!((a.transpose() * &b).abs().max() < 1e-12);
                assert!((b.transpose() * &b - DMatrix::identity(expect, expect)).abs().max() < 1e-12);
            }
        }
    }

    #[test]
    fn inward_normals_squeeze_is_internal() {
        let g = paper_grasp(ContactModel::Point, 3);
        let theta = 0.8;
        let f: Vec<Planar> = g
            .attach_m
            .iter()
            .map(|r| {
                let n = inward_normal(theta, r) * 10.0;
                Vector3::new(0.0, n.x, n.y)
            })
            .collect();
        assert!(g.net_wrench(theta, &f).norm() < 1e-12);
        let mut fs = vec![Vector3::zeros(); 3];
        g.squeeze_component_into(theta, &f, &mut fs);
        for (a, b) in f.iter().zip(&fs) {
            assert!((a - b).norm() < 1e-12);
        }
    }

    #[test]
    fn squeeze_component_is_the_orthogonal_projection() {
        for contact in [ContactModel::Point, ContactModel::Rigid] {
            let g = paper_grasp(contact, 4);
            let theta = -0.6;
            let f: Vec<Planar> = (0..4).map(|i| Vector3::new(0.3 * i as f64, 1.0 - i as f64, 0.5 * i as f64)).collect();
            let mut fs = vec![Vector3::zeros(); 4];
            g.squeeze_component_into(theta, &f, &mut fs);
            let b = g.squeeze_basis(theta);
            let expect = &b * b.transpose() * g.stack(&f);
            assert!((g.stack(&fs) - expect).abs().max() < 1e-12, "{contact:?}");
        }
    }

    #[test]
    fn squeeze_subspace_turns_with_the_load() {
        let g = paper_grasp(ContactModel::Rigid, 3);
        let b0 = g.squeeze_basis(0.0);
        let theta = 1.1;
        let turned: Vec<Planar> = g.unstack(&b0.column(0).into_owned()).iter().map(|v| to_world(theta, v)).collect();
        assert!(g.net_wrench(theta, &turned).norm() < 1e-12);
    }

    #[test]
    fn degenerate_grasps_are_refused() {
        let one = Grasp { contact: ContactModel::Point, attach_m: vec![Vector2::new(0.1, 0.0)] };
        assert_eq!(one.check(), Err(GraspDefect::TooFewRobots(1)));
        let same =
            Grasp { contact: ContactModel::Point, attach_m: vec![Vector2::new(0.1, 0.0), Vector2::new(0.1, 0.0)] };
        assert!(matches!(same.check(), Err(GraspDefect::Singular(_))));
        assert!(paper_grasp(ContactModel::Point, 2).check().is_ok());
    }

    #[test]
    fn frame_turns_are_inverse() {
        let v = Vector3::new(0.2, -1.0, 3.0);
        let w = to_world(0.9, &v);
        assert!((to_contact(0.9, &w) - v).norm() < 1e-15);
        assert!((w.fixed_rows::<2>(1).norm() - v.fixed_rows::<2>(1).norm()).abs() < 1e-14);
    }
}
