// The infinite periodic track: Floquet solver, stationary and moving harmonic loads, free waves,
// decay rates and the critical speed. See docs/theory.md for every formula used here.
#pragma once
#include <Eigen/Dense>
#include <memory>
#include <vector>

#include "beam.hpp"
#include "params.hpp"
#include "support.hpp"

namespace slabtrack {

/// Numerical settings of the stationary (folded Brillouin-zone) integral. The integrand is
/// periodic and analytic in b, so the trapezoidal rule converges geometrically; the number of
/// points is doubled until two successive results agree to rel_tol.
struct StationaryOptions {
  int min_points = 32;
  int max_points = 32768;
  double rel_tol = 1e-9;
};

/// Numerical settings of the moving-load wavenumber integral over the whole real b line.
/// Midpoint rule with step db for |b| <= b_fine, and steps 2 db, 4 db, ... on the octaves
/// [b_fine 2^k, b_fine 2^(k+1)], k < octaves; the free-rail 1/D tail beyond is added analytically.
/// The damping discontinuity at b = W/v (w = 0, hysteretic sgn) is always a cell boundary.
struct MovingOptions {
  /// [rad/m]; 0 = automatic: 0.45 times the smallest distance of the integrand's poles from the
  /// real axis, |Im q| / (1 + v |dq/dw|) over the Bloch waves q at W (the midpoint rule's error is
  /// then about exp(-2 pi / 0.45) ~ 1e-6 of the pole's weight), clamped to [0.002, 0.02].
  double db = 0.0;
  /// Factor on the automatic step (and its clamps): 2 trades the ~1e-6 error for ~1e-3 at half the cost.
  double db_scale = 1.0;
  double db_max = 0.02;  ///< upper clamp of the automatic step (before db_scale) [rad/m]
  double b_fine = 0.0;   ///< [rad/m]; 0 = automatic: max(b_fine_floor, 3 |Re q_rail(W)|)
  double b_fine_floor = 20.0;  ///< [rad/m]
  int octaves = 4;
  double octave_growth = 2.0;  ///< step ratio from one octave to the next (>= 1)
  bool tail_correction = true;  ///< count the last octave twice for the fastener terms (O(1/B) tail)
  /// false: skip the rail and slab envelopes at the positions (closed-form sums, the costly part);
  /// the harmonics and the rail-seat quantities (pad, slab_seat) are still computed.
  bool envelopes = true;
};

struct StationaryResult {
  Eigen::VectorXcd rail;  ///< rail displacement [m/N] at the requested rail points
  Eigen::VectorXcd slab;  ///< support displacement [m/N] at the requested points
  int points = 0;         ///< Brillouin-zone points used
};

struct MovingResult {
  Eigen::VectorXcd rail;       ///< envelope u exp(-i W t) of the rail displacement at the load [m/N]
  Eigen::VectorXcd slab;       ///< envelope of the support displacement under the load [m/N]
  Eigen::VectorXcd harmonics;  ///< A_n(0), n = -H..H: rail envelope = sum_n A_n exp(i 2 pi n p / L)
  /// Envelope of the force in the fastener nearest the load [N/N], positive compressing the pad
  /// (pushing the rail up and the support down).
  Eigen::VectorXcd pad;
  /// Envelope of the support (slab or sleeper) displacement under the fastener nearest the load [m/N].
  Eigen::VectorXcd slab_seat;
  int points = 0;              ///< wavenumber points used
};

/// Fixed-frame wavenumber-frequency content of the moving-load response: the rail field is
/// u(x, t) = (1/2pi) sum_j weight_j sum_n U_n(b_j) exp(i (k_n x + (W - b_j v) t)), k_n = b_j + 2 pi n/L.
struct MovingSpectrum {
  Eigen::VectorXd b;        ///< wavenumber nodes [rad/m]
  Eigen::VectorXd weight;   ///< quadrature weights [rad/m]
  Eigen::VectorXd omega;    ///< W - b v [rad/s]
  Eigen::MatrixXcd rail;    ///< U_n(b_j) [m/N per (rad/m)], rows j, columns n = -H..H
  /// The support field alike: w(x, t) = (1/2pi) sum_j weight_j sum_n S_n(b_j) exp(i (k_n x + omega_j t))
  /// (see SupportAtFrequency::harmonics; for sleepers a row of point values).
  Eigen::MatrixXcd slab;
};

class TrackModel {
 public:
  explicit TrackModel(const TrackParams& params);
  ~TrackModel();
  TrackModel(const TrackModel&) = delete;
  TrackModel& operator=(const TrackModel&) = delete;

  const TrackParams& params() const { return p_; }
  double cell_length() const { return p_.cell_length; }
  const std::vector<double>& fasteners() const { return p_.fastener.positions; }

  /// Complex stiffness of one fastener at w [N/m].
  cd fastener_stiffness(double w) const;

  /// Stationary unit harmonic load exp(i 2 pi f t) on the rail at x_load [m]: rail displacement at
  /// x_rail and support displacement at x_slab (track positions, any cell) [m/N]. f > 0 [Hz].
  StationaryResult stationary(double f, double x_load, const std::vector<double>& x_rail,
                              const std::vector<double>& x_slab, const StationaryOptions& opt = {}) const;

  /// Unit load exp(i 2 pi f t) moving at speed v [m/s] in +x: envelopes at load positions p in
  /// one cell [m] and the rail harmonics A_n for |n| <= n_harmonics. 0 <= v < critical_speed().
  MovingResult moving(double v, double f, const std::vector<double>& positions, int n_harmonics,
                      const MovingOptions& opt = {}) const;

  /// The same moving load observed at offsets xi [m] from it (x_load + xi, moving with it; xi > 0
  /// ahead of the load): one result per offset, with the load positions p as above. For xi != 0:
  /// `harmonics` are A_n(xi) (rail envelope at the observer = sum_n A_n(xi) exp(i 2 pi n p / L)),
  /// `rail` is that sum at the positions, `pad` and `slab_seat` belong to the fastener nearest the
  /// observer, and `slab` is empty. An offset of exactly 0 gives what moving() gives. One pass over
  /// the wavenumbers serves all offsets (docs/theory.md, "Several contacts").
  std::vector<MovingResult> moving_offsets(double v, double f, const std::vector<double>& positions,
                                           const std::vector<double>& offsets, int n_harmonics,
                                           const MovingOptions& opt = {}) const;

  /// The same integral, returned as its fixed-frame wavenumber-frequency content.
  MovingSpectrum moving_spectrum(double v, double f, int n_harmonics, const MovingOptions& opt = {}) const;

  /// Free (Bloch) waves at f [Hz]: wavenumbers q [rad/m] of the waves exp(i(w t - q x)) that decay
  /// in +x (Im q <= 0), Re q folded to [-pi/L, pi/L), sorted by increasing attenuation.
  std::vector<cd> bloch_wavenumbers(double f) const;

  /// EN 15461 decay rate [dB/m] per one-third-octave band (centres [Hz]) of the rail ("rail") or
  /// the support ("slab") for excitation on the rail at x_ref; 29 standard positions in units of
  /// the mean fastener spacing, band energy = mean over points_per_band log-spaced frequencies.
  std::vector<double> decay_rate(const std::vector<double>& band_centres, double x_ref, bool slab,
                                 int points_per_band = 9) const;

  /// Lowest critical speed [m/s]: the minimum phase velocity of the free waves of the smeared
  /// (continuously supported, undamped) track.
  double critical_speed() const { return critical_speed_; }

  /// Mean fastener spacing L / N [m].
  double mean_spacing() const { return p_.cell_length / static_cast<double>(p_.fastener.positions.size()); }

 private:
  struct FloquetPoint;  // per-b workspace
  void check_speed(double v) const;
  MovingOptions resolved(const MovingOptions& opt, double W, double v) const;
  std::vector<MovingResult> moving_impl(double v, double f, const std::vector<double>& positions,
                                        const std::vector<double>& offsets, int n_harmonics, const MovingOptions& opt) const;
  double compute_critical_speed() const;

  TrackParams p_;
  Beam rail_;
  std::unique_ptr<Support> support_;
  double critical_speed_ = 0.0;
};

/// The 29 EN 15461 excitation distances in units of the fastener spacing.
const std::vector<double>& en15461_distances();

/// EN 15461 Formula 1: DR = 4.343 / sum_n (|A_n|^2/|A_0|^2) dx_n [dB/m], for band magnitudes
/// squared a2[n] at distances x[n] [m] (x[0] = 0).
double en15461_decay(const std::vector<double>& x, const std::vector<double>& a2);

}  // namespace slabtrack
