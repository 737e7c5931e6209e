// The moving Green's function of the track seen by a contact point moving at constant speed v:
//   u(t) = int_0^T h(phi(t), s) F(t - s) ds,   h(phi, s) = (1/2pi) int E(phi; W) exp(i W s) dW,
// where E(phi; W) is the moving-load envelope (TrackModel::moving) at load position phi in the cell
// for the carrier W: for F = exp(i W t) the convolution gives exp(i W t) E(phi(t); W), the steady
// moving-load response, so any force history is exact up to the discretisation below.
//
// Discretisation (docs/theory.md, "Moving Green's function"):
//  - lags s_i = i dt, i = 0..n_lags-1 (T = n_lags dt);
//  - carriers W_m = 2 pi m df, df = 1 / (n_fft dt) with n_fft >= 2 n_lags (the response must have
//    decayed within n_fft dt, or it wraps around), up to f_max; E(phi; -W) = conj E(phi; W);
//  - h at the phases phi_j = j L / n_phases from the rail harmonics A_n(W) (|n| <= n_harmonics);
//  - a raised-cosine taper over the top fraction of the band limits the Gibbs ringing of the
//    truncated spectrum;
//  - the table stores h(phi_j, s_i) dt, so that u_k = sum_i table(j(k), i) F_{k-i}.
// The kernel is causal only if the track's damping is (dashpots); hysteretic loss factors give an
// acausal h whose part at s < 0 is dropped.
#pragma once
#include <Eigen/Dense>
#include <vector>

#include "track.hpp"

namespace slabtrack {

struct KernelOptions {
  double dt = 5e-5;        ///< internal step [s]
  double length = 0.05;    ///< kernel length T [s]
  int phases = 64;         ///< phase samples over one cell
  int n_harmonics = 40;    ///< |n| <= n_harmonics of the rail envelope
  double f_max = 0.0;      ///< highest carrier [Hz]; 0 = 0.4 / dt
  double taper = 0.2;      ///< fraction of the band under the raised-cosine taper
  MovingOptions quadrature;
};

class MovingKernel {
 public:
  MovingKernel(const TrackModel& model, double speed, const KernelOptions& opt);

  int lags() const { return static_cast<int>(table_.cols()); }
  int phases() const { return static_cast<int>(table_.rows()); }
  double dt() const { return dt_; }
  double cell_length() const { return L_; }
  /// h(phi_j, s_i) dt [m/N]: rows phases, columns lags.
  const Eigen::MatrixXd& table() const { return table_; }
  /// Phase row for a contact position x [m] (nearest phase sample).
  int phase_index(double x) const;
  /// u_k = sum_i table(j, i) F_{k-i} for a force history newest first (F[0] = F_k) [m].
  double convolve(int phase_row, const double* force_newest_first, int n) const;

 private:
  double dt_ = 0.0, L_ = 0.0;
  Eigen::MatrixXd table_;
};

}  // namespace slabtrack
