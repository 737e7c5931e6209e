// The moving Green's functions of the track seen by a contact point moving at constant speed v:
//   y(t) = int_0^T h_y(phi(t), s) F(t - s) ds,   h_y(phi, s) = (1/2pi) int E_y(phi; W) exp(i W s) dW,
// where E_y(phi; W) is the moving-load envelope (TrackModel::moving) of output y at load position phi
// in the cell for the carrier W: for F = exp(i W t) the convolution gives exp(i W t) E_y(phi(t); W),
// the steady moving-load response, so any force history is reproduced up to the discretisation below.
// Outputs y: rail displacement, rail velocity, support displacement under the fastener nearest the
// contact, and the force in that fastener.
//
// Discretisation (docs/fmu.md, "The moving Green's function"):
//  - internal step dt; lags s_i = i dt, i = 0..n-1 (T = n dt);
//  - the force is piecewise linear between samples (first-order hold), so the discrete kernel is
//    c_i = int h(s) Lambda(s/dt - i) ds (Lambda the unit hat), exact and causal for such a force;
//  - carriers W_m = 2 pi m df, df = 1 / (oversampling T), up to f_max <= 1/(2 dt), E(-W) = conj E(W);
//  - the jump (and, under a dashpot, the delta) of h at s = 0 is fitted on s < 0 and integrated
//    exactly; the smooth rest goes through an FFT with the hat's sinc^2 and a raised-cosine taper;
//  - phases phi_j = phase_origin + j L / P; the rail quantities come from the harmonics A_n (|n| <= H),
//    E = sum_n A_n exp(i 2 pi n phi / L) and the velocity sum_n i (W + 2 pi n v / L) A_n exp(...);
//    the rail-seat quantities are evaluated at each phase directly (they jump where the nearest
//    fastener changes, so they are not expanded in harmonics); a standing track (v = 0) uses the
//    stationary receptances instead.
// The kernel is causal only if the track's damping is: build it for kelvin_voigt_equivalent().
#pragma once
#include <cstdint>
#include <memory>
#include <vector>

#include "track.hpp"

namespace slabtrack {

enum class KernelOutput : int { RailDisplacement = 0, RailVelocity = 1, SlabDisplacement = 2, PadForce = 3 };
constexpr int kKernelOutputs = 4;

/// The moving-load quadrature used for the kernel: coarser than the reference default (the
/// convergence study in docs/fmu.md puts its error below 1e-3 of the envelope).
MovingOptions kernel_quadrature();

struct KernelOptions {
  double dt = 1e-4;        ///< internal step [s]
  double length = 0.1;     ///< kernel length T [s] (rounded up to a multiple of 64 steps)
  int phases = 200;        ///< phase samples over one cell
  int n_harmonics = 60;    ///< |n| <= n_harmonics of the rail envelope
  double f_max = 0.0;      ///< highest carrier [Hz], at most 1/(2 dt); 0 = 1/(2 dt)
  double taper = 0.3;      ///< fraction of [0, f_max] under the raised-cosine taper
  int oversampling = 2;    ///< carrier spacing 1/(oversampling T); >= 2 keeps s < 0 apart from s > 0
  /// [Hz] carriers above it are solved every 2nd (every 4th above 2.5 thin_above) with a coarser
  /// wavenumber step, and the others interpolated; 0 = every carrier solved.
  double thin_above = 1500.0;
  int fit_samples = 16;    ///< samples at s < 0 that fix the jump and delta of h at s = 0 (see the .cpp)
  int threads = 0;         ///< worker threads for the carriers; 0 = all hardware threads
  MovingOptions quadrature = kernel_quadrature();
};

/// Validates the options (ParameterError names kernel.<field>).
void validate(const KernelOptions& opt);

class MovingKernel {
 public:
  /// Builds the kernel for the track at speed v [m/s] (0 <= v < critical speed), observed at
  /// `offset` [m] from the load (0: at the load; xi > 0: ahead of it, the cross term between
  /// two contacts xi apart; docs/fmu.md, "Several contacts").
  MovingKernel(const TrackModel& model, double v, const KernelOptions& opt, double offset = 0.0);
  /// The kernels for several offsets in one pass over the carriers (one Floquet solve per
  /// wavenumber serves them all); result q belongs to offsets[q].
  static std::vector<std::shared_ptr<const MovingKernel>> build(const TrackModel& model, double v, const KernelOptions& opt,
                                                                const std::vector<double>& offsets);
  /// Restores a kernel from its parts (the disk cache); checks the sizes.
  MovingKernel(double dt, double cell_length, double phase_origin, int phases, int lags, std::vector<double> data,
               std::vector<int> seat, std::vector<double> fasteners, double offset = 0.0);

  int lags() const { return lags_; }
  int phases() const { return phases_; }
  double dt() const { return dt_; }
  double cell_length() const { return L_; }
  double phase_origin() const { return phi0_; }
  /// Where the response is observed, from the load [m].
  double offset() const { return offset_; }
  /// c_i(phi_j) for output o, i = 0..lags-1 [m/N, m/(s N), m/N, N/N].
  const double* row(KernelOutput o, int j) const {
    return data_.data() + (static_cast<std::size_t>(o) * phases_ + j) * lags_;
  }
  /// Index (within the cell) of the fastener nearest the observer of phase sample j.
  int seat(int j) const { return seat_[j]; }
  const std::vector<double>& data() const { return data_; }
  const std::vector<int>& seats() const { return seat_; }
  /// Fastener positions within the cell [m].
  const std::vector<double>& fasteners() const { return fasteners_; }
  /// Carriers solved when the kernel was built (0 for a kernel from the cache).
  int carriers_solved() const { return carriers_solved_; }

  /// Phase sample at or below a contact position x [m] and the fraction to the next one.
  struct Phase {
    int j = 0, j1 = 0;  ///< the samples around x (j1 = j + 1 mod P)
    double frac = 0.0;  ///< (x - phi_j) / (L / P) in [0, 1)
    int seat = 0;       ///< the fastener nearest the observer x + offset (the rail-seat outputs take its rows)
  };
  /// x is the load's position.
  Phase phase(double x) const;

  /// y = sum_i c_i(phi) F_i for a force history newest first (F[0] = F_k), n >= 1 samples (the
  /// missing older ones are zero); rows interpolated linearly in phase (the rail-seat outputs,
  /// where the two rows belong to different fasteners, extrapolate from the two rows of the
  /// fastener nearest x).
  double convolve(KernelOutput o, const Phase& ph, const double* force_newest_first, int n) const {
    return convolve_from(o, ph, 0, force_newest_first, n);
  }
  /// sum_{i < n} c_(first + i)(phi) F[i]: the history aligned to lag `first` (n + first <= lags).
  double convolve_from(KernelOutput o, const Phase& ph, int first, const double* F, int n) const;
  /// The same in single precision, with `rows_f` a float copy of data() (same layout) and a float
  /// history, summed in float: half the memory traffic and twice the SIMD width, for the cross
  /// terms of several contacts, whose rounding (about 1e-7 of the term) is far below the kernel's
  /// accuracy (1e-3).
  double convolve_from(KernelOutput o, const Phase& ph, int first, const float* F, int n, const float* rows_f) const;
  /// c_0(phi): the instantaneous response to the newest sample.
  double feedthrough(KernelOutput o, const Phase& ph) const;

 private:
  struct Blend {
    int a, b;  // rows
    double w;  // value = row a + w (row b - row a)
  };
  Blend blend(KernelOutput o, const Phase& ph) const;
  MovingKernel() = default;
  double dt_ = 0.0, L_ = 0.0, phi0_ = 0.0, offset_ = 0.0;
  int phases_ = 0, lags_ = 0, carriers_solved_ = 0;
  std::vector<double> data_;  // [output][phase][lag]
  std::vector<int> seat_;
  std::vector<double> fasteners_;
};

}  // namespace slabtrack
