// What the fasteners of one cell stand on. Three support types behind one interface:
//  - SeparateSlabs: a finite free-free Euler slab of length Ls on an elastic layer, solved exactly;
//  - ContinuousSlab: a second infinite beam on the layer, with its own periodic Green's sum;
//  - Sleepers: a lumped mass on ballast under each fastener.
// A support, evaluated at one angular frequency w, gives for Floquet wavenumber b
//   H_kl: the support displacement at fastener k of cell 0 due to fastener forces F_l exp(i b j L)
//         acting downward on the support at fastener l of every cell j [m/N];
//   the support displacement at any track position x due to the same force pattern.
#pragma once
#include <Eigen/Dense>
#include <memory>
#include <vector>

#include "beam.hpp"
#include "params.hpp"

namespace slabtrack {

/// A track position x [m] resolved into cell index j and local coordinate s in [0, L).
struct CellPoint {
  int cell = 0;
  double s = 0.0;
};
CellPoint locate(double x, double L);

class SupportAtFrequency {
 public:
  virtual ~SupportAtFrequency() = default;
  /// H (N x N) [m/N] for Floquet wavenumber b [rad/m].
  virtual void fastener_matrix(double b, Eigen::MatrixXcd& H) const = 0;
  /// Row r (size N) of the support displacement at track position x [m] [m/N].
  virtual void response_row(double b, double x, Eigen::Ref<Eigen::RowVectorXcd> row) const = 0;
  /// True if H does not depend on b (separate slabs, sleepers).
  virtual bool local_in_cells() const = 0;
  /// Spatial harmonics of the support field for fastener forces R (Floquet wavenumber b):
  ///   W_n = (1/L) int_cell w(x) exp(-i k_n x) dx,  k_n = b + 2 pi n / L,  n = -H..H (out has 2H+1 rows),
  /// so that w(x) = sum_n W_n exp(i k_n x). For sleepers the field is the sleeper displacements as
  /// point values (a row of Dirac pulses), W_n = (1/L) sum_l w_l exp(-i k_n a_l) [m^2/N per m].
  virtual void harmonics(double b, const Eigen::VectorXcd& R, Eigen::Ref<Eigen::VectorXcd> out) const = 0;
};

class Support {
 public:
  virtual ~Support() = default;
  virtual std::unique_ptr<SupportAtFrequency> at(double w) const = 0;
  /// Smeared (per unit length) properties for the critical-speed estimate: mass [kg/m],
  /// foundation stiffness [N/m^2] and bending stiffness [N m^2] (0 for lumped sleepers).
  virtual double smeared_mass() const = 0;
  virtual double smeared_stiffness() const = 0;
  virtual double smeared_bending() const = 0;
};

/// Builds the support of the given track parameters.
std::unique_ptr<Support> make_support(const TrackParams& p);

/// Exact receptance of a free-free Euler beam of length Ls on a Winkler layer at one frequency:
///   w(y) = g(y - y0) + sum_r [C_r exp(-i q_r y) + D_r exp(-i q_r (Ls - y))],
/// with the free-end conditions w'' = w''' = 0 at y = 0 and y = Ls (one 4x4 LU per frequency).
/// Every exponential is referenced to the end (or load) it decays from; products of the precomputed
/// factors E(y) = exp(-i q y) and F(y) = exp(-i q (Ls - y)) replace exponentials in the hot loops.
class FreeFreeSlab {
 public:
  FreeFreeSlab(const Beam& beam, double length, cd foundation, double w);
  /// Point factors of y in [0, Ls]: E_r = exp(-i q_r y), F_r = exp(-i q_r (Ls - y)).
  struct Point {
    double y = 0.0;
    std::array<cd, 2> E{}, F{}, Einv{}, Finv{};
  };
  Point point(double y) const;
  /// Coefficients (C1, C2, D1, D2) for a unit force at the load point.
  Eigen::Vector4cd coefficients(const Point& load) const;
  /// Displacement at a point for a unit force at the load point with its coefficients [m/N].
  cd displacement(const Point& at, const Point& load, const Eigen::Vector4cd& c) const;
  /// Displacement at y for a unit force at y0 [m/N] (convenience; slow path).
  cd receptance(double y, double y0) const {
    const Point l = point(y0);
    return displacement(point(y), l, coefficients(l));
  }
  const Waves& waves() const { return waves_; }

 private:
  Waves waves_;
  double Ls_;
  Eigen::PartialPivLU<Eigen::Matrix4cd> lu_;
  std::array<cd, 2> iq2_{}, iq3_{};  // (i q)^2, (i q)^3
};

}  // namespace slabtrack
