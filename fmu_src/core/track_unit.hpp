// The time-stepping unit behind the FMU: one contact on the track, driven by a force and a contact
// position, answering with the rail displacement, rail velocity, support displacement and pad force
// at the contact. It convolves the force history with the moving Green's functions of a
// MovingKernel (docs/fmu.md, "Time stepping").
//
// Time: internal samples t_k = t_start + k dt. The force is piecewise linear between samples (the
// kernel's first-order hold). A communication step [t, t + h] commits the samples t_k in [t, t + h)
// with the inputs extrapolated from t by their derivatives (0 unless given: the force is held, the
// position moves at the speed). The outputs at the current time t interpolate linearly between the
// committed sample before t and the "open" sample t_k >= t, which takes the current inputs: so the
// outputs feed through the current force (the directional derivative) and any step size works.
//
// Errors: InputError (bad input or call; the state is unchanged) and the core's ParameterError.
#pragma once
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "moving_kernel.hpp"

namespace slabtrack {

/// A refused input or call. The unit's state is unchanged.
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct UnitOutputs {
  double rail_displacement = 0.0;  ///< [m], positive down
  double rail_velocity = 0.0;      ///< [m/s]
  double slab_displacement = 0.0;  ///< support under the fastener nearest the contact [m]
  double pad_force = 0.0;          ///< force in that fastener [N], positive compressing the pad
  double phase = 0.0;              ///< contact position within the cell [m], in [0, L)
};

/// Several contacts on one rail, a fixed distance apart (the wheels of a train), coupled through
/// the track: the response under contact i is sum_j h_ij * F_j, with h_ij the moving Green's
/// function observed at the offset x_i - x_j from the load (docs/fmu.md, "Several contacts").
struct ContactKernels {
  /// Position of contact i along the track relative to contact 0 [m] (wheel_offsets[0] = 0).
  std::vector<double> wheel_offsets;
  /// One kernel per distinct offset x_i - x_j (MovingKernel::offset()).
  std::vector<std::shared_ptr<const MovingKernel>> kernels;
  /// pair[i * N + j]: the kernel of receiver i and source j.
  std::vector<int> pair;
};

/// The distinct offsets x_i - x_j (i, j < N; equal within 1e-9 m merged) and the pair table of
/// ContactKernels for them. Checks the offsets: finite, distinct, wheel_offsets[0] = 0.
std::vector<double> pair_offsets(const std::vector<double>& wheel_offsets, std::vector<int>& pair);

class TrackUnit {
 public:
  /// One contact. speed [m/s]: the kernel's speed (the default position rate); position_tolerance
  /// [m]: how far a new position may lie from the previous one advanced at the speed.
  TrackUnit(std::shared_ptr<const MovingKernel> kernel, double speed, double position_tolerance);
  /// Several contacts (the kernels must share their time step, length and cell).
  TrackUnit(ContactKernels contacts, double speed, double position_tolerance);

  /// Back to the start at time t0 with the current inputs kept. The history before t0 is the
  /// constant force `preload` [N] per contact (0: an empty history, the undeflected track): the
  /// track then starts in the steady state of those forces moving at the speed, its static
  /// deflection, so that a vehicle can start in equilibrium.
  void start(double t0, double preload = 0.0);
  void start(double t0, const std::vector<double>& preload);

  // Inputs at the current time. Finite values only; a position that jumps or runs backwards
  // against the previous one (once started) is refused. The position is that of contact 0.
  void set_force(double F) { set_force(0, F); }
  void set_force(int contact, double F);
  void set_position(double x);
  void set_force_derivative(double dF) { set_force_derivative(0, dF); }
  void set_force_derivative(int contact, double dF);
  void set_position_derivative(double dx);
  void set_position_tolerance(double tol);

  int contacts() const { return N_; }
  double wheel_offset(int contact) const { return off_[contact]; }
  double time() const { return t_; }
  double force(int contact = 0) const { return F_[contact]; }
  double position() const { return x_; }

  /// Advance from current_time (which must be the unit's time) by h > 0.
  void step(double current_time, double h);

  UnitOutputs outputs(int contact = 0) const;
  /// One kernel output under a contact at the current time (what outputs() computes for each).
  double output(KernelOutput o, int contact = 0) const { return value(o, contact, 0.0); }
  /// The position of contact 0 within the cell [m].
  double phase() const;
  /// d(output under contact i)/d(force of contact j) at the current time (forces held).
  double feedthrough(KernelOutput o, int i = 0, int j = 0) const;
  /// d(output under contact i)/d(contact position) at the current time (all contacts moved
  /// together; central difference over a quarter of the phase spacing).
  double position_derivative(KernelOutput o, int i = 0) const;

  /// The complete state, pointer-free and versioned; restore() checks the format, the version and
  /// that the state belongs to a unit with the same kernel.
  std::vector<std::uint8_t> serialize() const;
  /// The same into `b`, reusing its capacity (an FMU state saved at every step allocates once).
  void serialize(std::vector<std::uint8_t>& b) const;
  void restore(const std::vector<std::uint8_t>& bytes);

  /// Fingerprint of the kernel and settings a state belongs to.
  std::uint64_t fingerprint() const { return fingerprint_; }

 private:
  double grid_time(std::int64_t k) const { return t0_ + static_cast<double>(k) * dt_; }
  // Times within this of a grid point are on it: far above the rounding of t (2e-16 |t|) for any
  // realistic run, far below dt. Step ends on the grid are snapped to it, so that rounding in the
  // sum of the step sizes never accumulates (decisions at the grid points stay the same in a
  // 10^6-step run as in a short one).
  double tolerance_time() const { return 1e-6 * dt_; }
  const MovingKernel& kernel(int i, int j) const { return *C_.kernels[C_.pair[i * N_ + j]]; }
  // Outputs o_first..o_last under contact i at the current time into y (position shifted by x_shift).
  void evaluate(int i, double x_shift, int o_first, int o_last, double* y) const;
  double value(KernelOutput o, int i, double x_shift) const;
  // History of contact j, newest first (and its float mirror, several contacts only).
  const double* history(int j) const { return ring_.data() + static_cast<std::size_t>(j) * 2 * n_ + head_; }
  const float* history_f(int j) const { return ringf_.data() + static_cast<std::size_t>(j) * 2 * n_ + head_; }
  // sum_{l < n} c_(first + l)^ij(ph) F_j(k - l): the cross terms (i != j) in single precision.
  double pair_convolve(KernelOutput o, int i, int j, const MovingKernel::Phase& ph, int first, int n) const;
  void fill_float_rings();
  void push_all(double tau);
  // Fraction alpha of the open sample in the outputs at t_, its time from t_ and its position.
  void open_sample(double& alpha, double& tau, double& xo) const;
  void check_contact(int i, const char* what) const;

  ContactKernels C_;
  int N_ = 1;
  std::vector<double> off_;  // wheel offsets
  double v_, tol_, dt_;
  std::uint64_t fingerprint_ = 0;
  int n_ = 0;  // kernel lags = history length

  // --- state (serialized)
  double t0_ = 0.0, t_ = 0.0;       // start time, current time
  std::int64_t k_next_ = 0;         // first uncommitted sample
  std::vector<double> F_, dF_;      // current forces and their derivatives, per contact
  double x_ = 0.0, dx_ = 0.0;       // current position (contact 0) and its derivative
  bool dx_given_ = false;
  double x_last_ = 0.0;             // position of the newest committed sample
  std::int64_t committed_ = 0;      // samples in the history (<= n_)
  int head_ = 0;                    // ring_[j 2 n_ + head_ ...][0, n_) newest first (mirrored buffers)
  std::vector<double> ring_;        // N 2 n_
  std::vector<float> ringf_;        // the same in float, for the cross terms (N > 1; not serialized)
  std::vector<std::vector<float>> kf_;  // float rows of the kernels of the cross pairs
};

}  // namespace slabtrack
