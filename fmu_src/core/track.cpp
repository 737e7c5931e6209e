#include "track.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "cell.hpp"
#include "quadrature.hpp"
#include "small_lu.hpp"

namespace slabtrack {

namespace {

void require_finite(const std::string& field, double x) {
  if (!std::isfinite(x)) throw ParameterError(field, "a finite value", x);
}

void require_finite(const std::string& field, const std::vector<double>& xs) {
  for (double x : xs) require_finite(field, x);
}

// Midpoint-rule pieces of the moving-load wavenumber integral.
struct Piece {
  double lo, hi;
  int n;
};

void add_piece(std::vector<Piece>& out, double lo, double hi, double h, bool split, double bstar) {
  auto push = [&](double a, double b) {
    if (b <= a) return;
    const int n = std::max(1, static_cast<int>(std::ceil((b - a) / h - 1e-9)));
    out.push_back({a, b, n});
  };
  if (split && bstar > lo && bstar < hi) {
    push(lo, bstar);
    push(bstar, hi);
  } else {
    push(lo, hi);
  }
}

}  // namespace

TrackModel::TrackModel(const TrackParams& params) : p_(params), rail_(rail_section(params.rail)) {
  validate(p_);
  support_ = make_support(p_);
  critical_speed_ = compute_critical_speed();
}

TrackModel::~TrackModel() = default;

cd TrackModel::fastener_stiffness(double w) const {
  return spring_stiffness(p_.fastener.stiffness, p_.fastener.loss_factor, p_.fastener.dashpot, w);
}

// ----------------------------------------------------------------------------- Floquet system
// For Floquet wavenumber b at frequency w, the fastener forces R (N) solve
//   (I / k_p + G_r(a_k - a_l) + H(a_k, a_l)) R = rhs.
struct TrackModel::FloquetPoint {
  Eigen::MatrixXcd M, H;
  SmallLU lu;
  std::vector<LatticeSum::Point> fp;  // the fasteners as lattice points
  void build(const LatticeSum& G, const SupportAtFrequency& sup, const std::vector<double>& a, cd kp, double b,
             bool refresh_support) {
    const int N = static_cast<int>(a.size());
    if (refresh_support || H.rows() != N) sup.fastener_matrix(b, H);
    fp.resize(N);
    for (int k = 0; k < N; ++k) fp[k] = G.point(a[k]);
    M.resize(N, N);
    for (int k = 0; k < N; ++k)
      for (int l = 0; l < N; ++l) M(k, l) = G.between(fp[k], fp[l]) + H(k, l);
    M.diagonal().array() += 1.0 / kp;
    lu.compute(M);
  }
};

StationaryResult TrackModel::stationary(double f, double x_load, const std::vector<double>& x_rail,
                                        const std::vector<double>& x_slab, const StationaryOptions& opt) const {
  require_positive("freq", f, "Hz");
  require_finite("x_load", x_load);
  require_finite("x_resp", x_rail);
  require_finite("x_resp", x_slab);
  const double w = 2.0 * kPi * f;
  const double L = p_.cell_length;
  const auto& a = p_.fastener.positions;
  const int N = static_cast<int>(a.size());
  const Waves rw = rail_.waves(w);
  const auto sup = support_->at(w);
  const bool refresh = !sup->local_in_cells();
  const cd kp = fastener_stiffness(w);
  // The rail point receptance at the load is always computed as well (output 0): it is the scale
  // against which convergence of every output is judged (see kReferenceFloor).
  std::vector<double> xr = {x_load};
  xr.insert(xr.end(), x_rail.begin(), x_rail.end());
  const int nr = static_cast<int>(xr.size()), ns = static_cast<int>(x_slab.size());

  FloquetPoint fp;
  Eigen::VectorXcd rhs(N), R(N);
  Eigen::RowVectorXcd row(N);
  Eigen::VectorXcd sum_r = Eigen::VectorXcd::Zero(nr), sum_s = Eigen::VectorXcd::Zero(ns);
  // Load and response points resolved into (cell, local coordinate): G(x - y) = z^(jx - jy) G(sx - sy),
  // and G(sx - sy) for two points of the cell is a product of per-point factors (LatticeSum::between).
  const CellPoint c0 = locate(x_load, L);
  std::vector<CellPoint> cr(nr);
  for (int i = 0; i < nr; ++i) cr[i] = locate(xr[i], L);
  auto add_node = [&](double b) {
    const LatticeSum G(rw, b, L);
    fp.build(G, *sup, a, kp, b, refresh);
    const LatticeSum::Point p0 = G.point(c0.s);
    const cd z = G.z();
    const cd zinv0 = std::pow(z, -c0.cell);
    for (int k = 0; k < N; ++k) rhs(k) = zinv0 * G.between(fp.fp[k], p0);
    R = fp.lu.solve(rhs);
    for (int i = 0; i < nr; ++i) {
      const LatticeSum::Point px = G.point(cr[i].s);
      const cd zx = std::pow(z, cr[i].cell);
      cd u = zx * zinv0 * G.between(px, p0);
      cd sum = 0.0;
      for (int k = 0; k < N; ++k) sum += R(k) * G.between(px, fp.fp[k]);
      u -= zx * sum;
      sum_r(i) += u;
    }
    for (int i = 0; i < ns; ++i) {
      sup->response_row(b, x_slab[i], row);
      sum_s(i) += (row * R)(0);
    }
  };
  // Each output converges to rel_tol relative to itself, but an output more than 60 dB below the
  // rail point receptance is only converged to rel_tol * kReferenceFloor of that receptance: far
  // transfer responses are cancellations of the integrand, resolved only to rounding, and near the
  // free-rail poles of a lightly damped rail (low frequencies) rounding is amplified: measured noise
  // about 1e-12 of the point receptance at 2 Hz on the default track.
  constexpr double kReferenceFloor = 1e-3;
  auto change = [&](const Eigen::VectorXcd& cur, const Eigen::VectorXcd& prev, double scale) {
    double worst = 0.0;
    for (Eigen::Index i = 0; i < cur.size(); ++i) {
      const double ref = std::max({std::abs(cur(i)), kReferenceFloor * scale, 1e-300});
      worst = std::max(worst, std::abs(cur(i) - prev(i)) / ref);
    }
    return worst;
  };

  // Trapezoidal rule on the periodic integrand over [-pi/L, pi/L): u = (L/2pi) int = mean of nodes.
  int M = std::max(2, opt.min_points);
  for (int j = 0; j < M; ++j) add_node(-kPi / L + 2.0 * kPi / L * j / M);
  Eigen::VectorXcd prev_r = sum_r / M, prev_s = sum_s / M;
  StationaryResult out;
  double last_change = std::numeric_limits<double>::infinity();
  double att = std::numeric_limits<double>::infinity();
  for (const cd& q : cell_bloch_wavenumbers(p_, rail_, w)) att = std::min(att, std::abs(q.imag()));
  constexpr double kPoleDistances = 16.0;
  const double stagnation_points = std::max(2048.0, kPoleDistances / std::max(att * L, 1e-12));
  while (true) {
    const int M2 = 2 * M;
    for (int j = 0; j < M; ++j) add_node(-kPi / L + 2.0 * kPi / L * (2 * j + 1) / M2);
    Eigen::VectorXcd cur_r = sum_r / M2, cur_s = sum_s / M2;
    const double scale = std::abs(cur_r(0));
    const double dr = change(cur_r, prev_r, scale), ds = change(cur_s, prev_s, scale);
    M = M2;
    prev_r = cur_r;
    prev_s = cur_s;
    const double worst = std::max(dr, ds);
    if (worst <= opt.rel_tol) break;
    // At max_points a small residual change (rounding, slow geometric convergence of a very short
    // cell) is accepted; a large one means the integrand has poles on the real axis.
    constexpr double kUnconvergedChange = 1e-5;
    if (M >= opt.max_points && worst <= kUnconvergedChange) break;
    if (M >= opt.max_points) {
      throw NumericalError("stationary wavenumber integral not converged at " + std::to_string(f) + " Hz with " +
                           std::to_string(M) + " points (change " + std::to_string(worst) +
                           "): a propagating free wave without damping? Give the track some damping.");
    }
    // Geometric convergence shrinks the change many times per doubling once M exceeds a few times
    // the inverse pole distance 1/(|Im q| L) of the least attenuated Bloch wave; beyond that, a
    // change that no longer halves is rounding noise.
    if (M >= stagnation_points && worst > 0.5 * last_change) break;
    last_change = worst;
  }
  out.rail = prev_r.tail(nr - 1);
  out.slab = prev_s;
  out.points = M;
  return out;
}

// ----------------------------------------------------------------------------- moving load
void TrackModel::check_speed(double v) const {
  if (!(std::isfinite(v) && v >= 0.0 && v < critical_speed_)) {
    throw ParameterError("speed", "0 <= speed < the lowest critical speed " + std::to_string(critical_speed_) + " m/s", v);
  }
}

namespace {

struct MovingGrid {
  std::vector<double> b, weight;
  // Weights for the fastener-force terms of the envelopes: on the last octave doubled. Over a
  // fastener those terms decay like C/b^2, so the part beyond B (C/B) equals the part on the last
  // octave [B/2, B]; counting that octave twice removes the O(1/B) truncation error.
  std::vector<double> tail_weight;
  double B = 0.0;  // the grid covers [-B, B]
};

MovingGrid moving_grid(const Beam& rail, double W, double v, const MovingOptions& opt) {
  if (!(opt.db > 0.0) || !std::isfinite(opt.db)) throw ParameterError("options.db", "a finite step > 0 rad/m", opt.db);
  if (opt.octaves < 0 || opt.octaves > 30) throw ParameterError("options.octaves", "an integer in [0, 30]", opt.octaves);
  require_range("options.octave_growth", opt.octave_growth, 1.0, 16.0, "");
  double B1 = opt.b_fine;
  if (!(B1 > 0.0)) {
    require_range("options.b_fine_floor", opt.b_fine_floor, 0.1, 1e6, "rad/m");
    B1 = opt.b_fine_floor;
    if (W > 0.0) {
      const Waves rw = rail.waves(W);
      for (const cd& q : rw.q) B1 = std::max(B1, 3.0 * std::abs(q.real()));
    }
  }
  const bool split = v > 0.0;
  const double bstar = split ? W / v : 0.0;
  std::vector<Piece> pieces;
  add_piece(pieces, -B1, B1, opt.db, split, bstar);
  double lo = B1, h = opt.db;
  for (int k = 0; k < opt.octaves; ++k) {
    h *= opt.octave_growth;
    add_piece(pieces, lo, 2.0 * lo, h, split, bstar);
    add_piece(pieces, -2.0 * lo, -lo, h, split, bstar);
    lo *= 2.0;
  }
  MovingGrid g;
  g.B = lo;
  const double last_octave = (opt.octaves > 0 && opt.tail_correction) ? 0.5 * lo : std::numeric_limits<double>::infinity();
  for (const Piece& p : pieces) {
    const double step = (p.hi - p.lo) / p.n;
    for (int j = 0; j < p.n; ++j) {
      const double b = p.lo + (j + 0.5) * step;
      g.b.push_back(b);
      g.weight.push_back(step);
      g.tail_weight.push_back(std::abs(b) >= last_octave ? 2.0 * step : step);
    }
  }
  return g;
}

// int_{|b| > B} db / D(b, W - b v): the free-rail tail, by Gauss-Legendre in t = B/|b|.
cd free_rail_tail(const Beam& rail, double W, double v, double B) {
  static const GaussRule g = gauss_legendre(24);
  cd sum = 0.0;
  for (std::size_t i = 0; i < g.x.size(); ++i) {
    const double t = g.x[i];
    const double jac = B / (t * t);
    for (double sgn_b : {1.0, -1.0}) {
      const double b = sgn_b * B / t;
      sum += g.w[i] * jac / rail.dynamic_stiffness(b, W - b * v);
    }
  }
  return sum;
}

// exp(-i 2 pi n a_k / L), rows n = -H..H, columns k.
// The sums S_n = sum_k c_k exp(-i 2 pi n a_k / L), n = -H..H, of the rail harmonics. When the N
// fasteners are equally spaced and fill the cell (a_k = a_0 + k d, L = N d, the default track),
// S_n = exp(-i 2 pi n a_0 / L) F_(n mod N) with the length-N DFT F of c: N^2 work instead of (2H+1) N.
struct HarmonicPhases {
  Eigen::MatrixXcd full;  // (2H+1) x N, the general case
  Eigen::MatrixXcd dft;   // N x N
  Eigen::VectorXcd pre;   // 2H+1
  int H = 0, N = 0;
  bool periodic = false;

  HarmonicPhases(const std::vector<double>& a, double L, int H_) : H(H_), N(static_cast<int>(a.size())) {
    const double d = N > 1 ? a[1] - a[0] : 0.0;
    periodic = N > 1 && std::abs(N * d - L) <= 1e-12 * L;
    for (int k = 2; k < N && periodic; ++k) periodic = std::abs(a[k] - a[0] - k * d) <= 1e-12 * (1.0 + std::abs(a[k]));
    if (periodic) {
      dft.resize(N, N);
      for (int m = 0; m < N; ++m)
        for (int k = 0; k < N; ++k) dft(m, k) = std::exp(-kI * (2.0 * kPi * ((m * k) % N) / N));
      pre.resize(2 * H + 1);
      for (int n = -H; n <= H; ++n) pre(n + H) = std::exp(-kI * (2.0 * kPi * n * a[0] / L));
    } else {
      full.resize(2 * H + 1, N);
      for (int n = -H; n <= H; ++n)
        for (int k = 0; k < N; ++k) full(n + H, k) = std::exp(-kI * (2.0 * kPi * n * a[k] / L));
    }
  }
  void apply(const Eigen::VectorXcd& c, Eigen::VectorXcd& S) const {
    if (!periodic) {
      S.noalias() = full * c;
      return;
    }
    const Eigen::VectorXcd F = dft * c;
    S.resize(2 * H + 1);
    for (int n = -H; n <= H; ++n) S(n + H) = pre(n + H) * F(((n % N) + N) % N);
  }
};

// U_n(b) = (delta_n0 - (1/L) sum_k R_k exp(-i k_n a_k)) / D(k_n, w), k_n = b + 2 pi n / L, n = -H..H.
// exp(i b a_k) for the fasteners: by recurrence when they are equally spaced.
void fastener_phases(double b, const std::vector<double>& a, bool equally_spaced, Eigen::VectorXcd& ea) {
  const int N = static_cast<int>(a.size());
  ea.resize(N);
  if (equally_spaced && N > 2) {
    const cd step = std::exp(kI * (b * (a[1] - a[0])));
    ea(0) = std::exp(kI * (b * a[0]));
    for (int k = 1; k < N; ++k) ea(k) = ea(k - 1) * step;
  } else {
    for (int k = 0; k < N; ++k) ea(k) = std::exp(kI * (b * a[k]));
  }
}

bool is_equally_spaced(const std::vector<double>& a) {
  if (a.size() < 3) return false;
  const double d = a[1] - a[0];
  for (std::size_t k = 2; k < a.size(); ++k)
    if (std::abs(a[k] - a[0] - k * d) > 1e-12 * (1.0 + std::abs(a[k]))) return false;
  return true;
}

template <class Out>
void rail_harmonics(const Beam& rail, double b, double w, double L, const Eigen::VectorXcd& ea,
                    const Eigen::VectorXcd& R, const HarmonicPhases& phase, Out&& out) {
  const int H = phase.H;
  const Eigen::VectorXcd c = R.cwiseProduct(ea.conjugate()) / L;
  thread_local Eigen::VectorXcd S;
  phase.apply(c, S);
  for (int n = -H; n <= H; ++n) {
    const double kn = b + 2.0 * kPi * n / L;
    out(n + H) = ((n == 0 ? 1.0 : 0.0) - S(n + H)) * rail.inverse_dynamic_stiffness(kn, w);
  }
}

}  // namespace

MovingOptions TrackModel::resolved(const MovingOptions& opt, double W, double v) const {
  MovingOptions o = opt;
  if (o.db == 0.0) {
    // The integrand resonates where b = +-q(W - b v) (mod 2 pi / L) for a Bloch wave q(w). Near such a
    // pole, b = b0 + delta with delta (1 +- v dq/dw) = +-i Im q: its distance from the real axis is
    // |Im q| / |1 +- v Re(dq/dw)|, smaller than |Im q| where the group velocity is low (band edges).
    constexpr double kPoleFraction = 0.45, kMinStep = 0.002;
    const double kMaxStep = o.db_max;
    double dist = std::numeric_limits<double>::infinity();
    if (W > 0.0) {
      const std::vector<cd> q0 = cell_bloch_wavenumbers(p_, rail_, W);
      std::vector<cd> q1;
      const double dW = 1e-4 * W;
      if (v > 0.0) q1 = cell_bloch_wavenumbers(p_, rail_, W + dW);
      for (std::size_t r = 0; r < q0.size(); ++r) {
        double slow = 0.0;  // |Re dq/dw| [s/m], with the folding of Re q undone
        if (v > 0.0 && r < q1.size()) {
          double dq = q1[r].real() - q0[r].real();
          const double zone = 2.0 * kPi / p_.cell_length;
          dq -= zone * std::round(dq / zone);
          slow = std::abs(dq) / dW;
        }
        const double shrink = 1.0 + v * slow;  // the worse of the two signs
        dist = std::min(dist, std::abs(q0[r].imag()) / shrink);
      }
    }
    require_range("options.db_scale", o.db_scale, 0.01, 100.0, "");
    require_range("options.db_max", o.db_max, 0.002, 10.0, "rad/m");
    o.db = o.db_scale * std::clamp(kPoleFraction * dist, kMinStep, kMaxStep);
  }
  return o;
}

MovingResult TrackModel::moving(double v, double f, const std::vector<double>& positions, int n_harmonics,
                                const MovingOptions& opt) const {
  return moving_impl(v, f, positions, {}, n_harmonics, opt).front();
}

std::vector<MovingResult> TrackModel::moving_offsets(double v, double f, const std::vector<double>& positions,
                                                     const std::vector<double>& offsets, int n_harmonics,
                                                     const MovingOptions& opt) const {
  require_finite("offsets", offsets);
  std::vector<double> nonzero;
  for (double xi : offsets)
    if (xi != 0.0) nonzero.push_back(xi);
  std::vector<MovingResult> all = moving_impl(v, f, positions, nonzero, n_harmonics, opt);
  std::vector<MovingResult> out;
  std::size_t next = 1;
  for (double xi : offsets) out.push_back(xi == 0.0 ? all.front() : all[next++]);
  return out;
}

namespace {
// sin(x)/x
double sinc(double x) { return std::abs(x) < 1e-8 ? 1.0 - x * x / 6.0 : std::sin(x) / x; }
// The offset terms oscillate as exp(i b d) over the wavenumber step h. Where h |d| / 2 is below
// this, the plain midpoint rule resolves them (and stays exponentially accurate on a uniform
// piece); above it, on the coarse outer octaves, Filon's weight h sinc(h d / 2) (exact for a
// piecewise constant rest of the integrand) keeps the unresolved oscillation from aliasing.
constexpr double kFilonAbove = 0.5;
// The wavenumber step for offsets: at most this over the largest |xi| [rad] (0.35 keeps the
// 17.5 m cross term within 2e-4 of the point receptance at 1 kHz; docs/theory.md).
constexpr double kOffsetStepPhase = 0.7;
}  // namespace

// The moving load at offset 0 (the exact envelopes, as documented at moving()) and, for each
// nonzero offset xi, the observer at x_load + xi: the same integrand times exp(i k_n xi). The
// step is capped at kOffsetStepPhase / max |xi|, the weights switch to Filon's where the step
// does not resolve exp(i b xi), and the last-octave tail doubling of the point terms is not
// applied to the offset terms (an oscillating tail has no O(1/B) part).
std::vector<MovingResult> TrackModel::moving_impl(double v, double f, const std::vector<double>& positions,
                                                  const std::vector<double>& offsets, int n_harmonics,
                                                  const MovingOptions& opt) const {
  check_speed(v);
  if (v == 0.0) require_positive("freq", f, "Hz");
  else require_range("freq", f, 0.0, std::numeric_limits<double>::max(), "Hz");
  require_finite("positions", positions);
  if (n_harmonics < 0 || n_harmonics > 100000) throw ParameterError("n_harmonics", "an integer in [0, 100000]", n_harmonics);
  const double W = 2.0 * kPi * f;
  const double L = p_.cell_length;
  const auto& a = p_.fastener.positions;
  const int N = static_cast<int>(a.size());
  const int P = static_cast<int>(positions.size());
  // The envelope is L-periodic in the load position: reduce to [0, L).
  std::vector<double> pcell(P);
  for (int i = 0; i < P; ++i) pcell[i] = locate(positions[i], L).s;
  // The fastener nearest each load position: index k and cell offset j (fastener k of cell j sits
  // at a_k + j L and carries the force R_k z^j).
  std::vector<int> near_k(P), near_j(P);
  for (int i = 0; i < P; ++i) {
    double best = std::numeric_limits<double>::infinity();
    for (int j = -1; j <= 1; ++j)
      for (int k = 0; k < N; ++k) {
        const double d = std::abs(pcell[i] - (a[k] + j * L));
        if (d < best) {
          best = d;
          near_k[i] = k;
          near_j[i] = j;
        }
      }
  }
  const int NH = 2 * n_harmonics + 1;
  MovingOptions ro = resolved(opt, W, v);
  double xi_max = 0.0;
  for (double xi : offsets) xi_max = std::max(xi_max, std::abs(xi));
  if (xi_max > 0.0) ro.db = std::min(ro.db, kOffsetStepPhase / xi_max);
  const MovingGrid grid = moving_grid(rail_, W, v, ro);

  const HarmonicPhases phase(a, L, n_harmonics);
  // Equally spaced positions (the FMU kernel's phases) get their phase factors by recurrence.
  const double spacing = P > 1 ? positions[1] - positions[0] : 0.0;
  bool uniform = P > 2;
  std::vector<int> shift(P, 0);
  for (int i = 0; i < P && uniform; ++i) {
    uniform = std::abs(positions[i] - positions[0] - i * spacing) <= 1e-12 * (1.0 + std::abs(positions[i]));
    shift[i] = static_cast<int>(std::lround((positions[i] - pcell[i]) / L));
    if (std::abs(shift[i]) > 4) uniform = false;
  }
  // The power of z = exp(i b L) that takes exp(-i b x_i) to the seat factor exp(-i b p_i) z^near_j.
  std::vector<int> z_exp(P, 0);
  int e_min = 0, e_max = 0;
  for (int i = 0; i < P; ++i) {
    z_exp[i] = shift[i] + near_j[i];
    e_min = std::min(e_min, z_exp[i]);
    e_max = std::max(e_max, z_exp[i]);
  }
  std::vector<cd> zpow(e_max - e_min + 1);

  // The offsets: the fastener nearest each observer p_i + xi (index, cell, and its distance from
  // the load, which sets the oscillation of the rail-seat terms).
  const int Q = static_cast<int>(offsets.size());
  std::vector<int> off_k(static_cast<std::size_t>(Q) * P), off_e(static_cast<std::size_t>(Q) * P);
  std::vector<double> off_d(static_cast<std::size_t>(Q) * P), filon(static_cast<std::size_t>(Q) * P);
  std::vector<double> filon_rail(Q);
  int q_min = 0, q_max = 0;
  for (int q = 0; q < Q; ++q)
    for (int i = 0; i < P; ++i) {
      const double xr = pcell[i] + offsets[q];
      const int c0 = static_cast<int>(std::floor(xr / L));
      double best = std::numeric_limits<double>::infinity();
      int bk = 0, bj = 0;
      for (int j = c0 - 1; j <= c0 + 1; ++j)
        for (int k = 0; k < N; ++k) {
          const double d = std::abs(xr - (a[k] + j * L));
          if (d < best) best = d, bk = k, bj = j;
        }
      const std::size_t qi = static_cast<std::size_t>(q) * P + i;
      off_k[qi] = bk;
      off_d[qi] = a[bk] + bj * L - pcell[i];
      // exp(-i b p_i) z^bj, = exp(-i b x_i) z^(shift_i + bj) for uniform positions (by recurrence)
      off_e[qi] = (uniform ? shift[i] : 0) + bj;
      q_min = std::min(q_min, off_e[qi]);
      q_max = std::max(q_max, off_e[qi]);
    }
  std::vector<cd> qpow(Q > 0 ? q_max - q_min + 1 : 0), qback(Q > 0 ? P : 0), qphase(Q);
  std::vector<Eigen::VectorXcd> q_harm(Q, Eigen::VectorXcd::Zero(NH)), q_pad(Q, Eigen::VectorXcd::Zero(P)),
      q_seat(Q, Eigen::VectorXcd::Zero(P));
  double filon_step = -1.0;  // the step the Filon weights were computed for

  MovingResult out;
  out.rail = Eigen::VectorXcd::Zero(P);
  out.slab = Eigen::VectorXcd::Zero(P);
  out.harmonics = Eigen::VectorXcd::Zero(NH);
  out.pad = Eigen::VectorXcd::Zero(P);
  out.slab_seat = Eigen::VectorXcd::Zero(P);
  FloquetPoint fp;
  Eigen::VectorXcd rhs(N), R(N), U(NH), S(N), ea(N);
  const bool equal_a = is_equally_spaced(a);
  Eigen::RowVectorXcd row(N);
  std::unique_ptr<SupportAtFrequency> sup;
  Waves rw;
  if (v == 0.0) {
    sup = support_->at(W);
    rw = rail_.waves(W);
  }
  const bool refresh = true;
  for (std::size_t j = 0; j < grid.b.size(); ++j) {
    const double b = grid.b[j], h = grid.weight[j], ht = grid.tail_weight[j];
    const double w = W - b * v;
    if (v != 0.0) {
      sup = support_->at(w);
      rw = rail_.waves(w);
    }
    const LatticeSum G(rw, b, L);
    fp.build(G, *sup, a, fastener_stiffness(w), b, refresh || v != 0.0);
    const cd invD0 = rail_.inverse_dynamic_stiffness(b, w);
    fastener_phases(b, a, equal_a, ea);
    rhs = ea * invD0;
    R = fp.lu.solve(rhs);
    rail_harmonics(rail_, b, w, L, ea, R, phase, U);
    out.harmonics += h * U;
    S.noalias() = fp.H * R;  // support displacement at the fasteners
    const cd z = G.z();  // exp(i b L)
    if (Q > 0) {
      if (h != filon_step) {
        filon_step = h;
        auto w = [&](double d) {
          const double x = 0.5 * h * std::abs(d);
          return x < kFilonAbove ? h : h * sinc(x);
        };
        for (int q = 0; q < Q; ++q) filon_rail[q] = w(offsets[q]);
        for (std::size_t qi = 0; qi < filon.size(); ++qi) filon[qi] = w(off_d[qi]);
      }
      for (int q = 0; q < Q; ++q) q_harm[q] += (filon_rail[q] * std::exp(kI * (b * offsets[q]))) * U;
      for (int e = q_min; e <= q_max; ++e) qpow[e - q_min] = std::pow(z, e);
      if (uniform) {
        cd back = std::exp(-kI * (b * positions[0]));
        const cd step = std::exp(-kI * (b * spacing));
        for (int i = 0; i < P; ++i, back *= step) qback[i] = back;
      } else {
        for (int i = 0; i < P; ++i) qback[i] = std::exp(-kI * (b * pcell[i]));
      }
      for (int q = 0; q < Q; ++q)
        for (int i = 0; i < P; ++i) {
          const std::size_t qi = static_cast<std::size_t>(q) * P + i;
          const cd c = filon[qi] * qback[i] * qpow[off_e[qi] - q_min];
          q_pad[q](i) += c * R(off_k[qi]);
          q_seat[q](i) += c * S(off_k[qi]);
        }
    }
    if (uniform && !opt.envelopes) {
      // The rail-seat quantities only (the FMU kernel): exp(-i b p_i) z^near_j = exp(-i b x_i) z^e_i.
      for (int e = e_min; e <= e_max; ++e) zpow[e - e_min] = std::pow(z, e);
      const Eigen::VectorXcd htR = ht * R, htS = ht * S;
      cd back = std::exp(-kI * (b * positions[0]));
      const cd step = std::exp(-kI * (b * spacing));
      for (int i = 0; i < P; ++i) {
        const cd c = back * zpow[z_exp[i] - e_min];
        out.pad(i) += c * htR(near_k[i]);
        out.slab_seat(i) += c * htS(near_k[i]);
        back *= step;
      }
      continue;
    }
    // exp(-i b p_i) for the reduced positions: by recurrence when the given positions are
    // equally spaced (the kernel's phases), p_i = x_i - cell_i L.
    cd back_next = 0.0, back_step = 0.0, zL = 0.0;
    if (uniform) {
      back_next = std::exp(-kI * (b * positions[0]));
      back_step = std::exp(-kI * (b * spacing));
      zL = std::exp(kI * (b * L));
    }
    for (int i = 0; i < P; ++i) {
      const double pp = pcell[i];
      cd back;
      if (uniform) {
        back = back_next;
        for (int c = 0; c < shift[i]; ++c) back *= zL;
        for (int c = 0; c > shift[i]; --c) back /= zL;
        back_next *= back_step;
      } else {
        back = std::exp(-kI * (b * pp));
      }
      const cd zj = near_j[i] == 0 ? cd(1.0) : (near_j[i] > 0 ? z : std::conj(z));
      out.pad(i) += ht * back * R(near_k[i]) * zj;
      out.slab_seat(i) += ht * back * S(near_k[i]) * zj;
      if (!opt.envelopes) continue;
      // Envelopes at the load positions (closed-form sums: no harmonic truncation).
      const LatticeSum::Point pt = G.point(pp);
      cd u = 0.0;
      for (int k = 0; k < N; ++k) u += R(k) * G.between(pt, fp.fp[k]);
      out.rail(i) += h * invD0 - ht * back * u;
      sup->response_row(b, pp, row);
      out.slab(i) += ht * back * (row * R)(0);
    }
  }
  // Free-rail tail beyond the grid.
  const cd tail = free_rail_tail(rail_, W, v, grid.B);
  out.harmonics(n_harmonics) += tail;
  if (opt.envelopes) out.rail.array() += tail;
  const double inv2pi = 1.0 / (2.0 * kPi);
  out.rail *= inv2pi;
  out.slab *= inv2pi;
  out.pad *= inv2pi;
  out.slab_seat *= inv2pi;
  out.harmonics *= inv2pi;
  out.points = static_cast<int>(grid.b.size());
  std::vector<MovingResult> all;
  all.push_back(std::move(out));
  for (int q = 0; q < Q; ++q) {
    MovingResult r;
    r.harmonics.resize(NH);
    for (int n = -n_harmonics; n <= n_harmonics; ++n)
      r.harmonics(n + n_harmonics) = q_harm[q](n + n_harmonics) * std::exp(kI * (2.0 * kPi * n * offsets[q] / L)) * inv2pi;
    r.pad = q_pad[q] * inv2pi;
    r.slab_seat = q_seat[q] * inv2pi;
    r.rail.resize(P);
    for (int i = 0; i < P; ++i) {
      cd u = 0.0;
      for (int n = -n_harmonics; n <= n_harmonics; ++n)
        u += r.harmonics(n + n_harmonics) * std::exp(kI * (2.0 * kPi * n * pcell[i] / L));
      r.rail(i) = u;
    }
    r.points = all.front().points;
    all.push_back(std::move(r));
  }
  return all;
}

MovingSpectrum TrackModel::moving_spectrum(double v, double f, int n_harmonics, const MovingOptions& opt) const {
  check_speed(v);
  if (v == 0.0) require_positive("freq", f, "Hz");
  else require_range("freq", f, 0.0, std::numeric_limits<double>::max(), "Hz");
  if (n_harmonics < 0 || n_harmonics > 100000) throw ParameterError("n_harmonics", "an integer in [0, 100000]", n_harmonics);
  const double W = 2.0 * kPi * f;
  const double L = p_.cell_length;
  const auto& a = p_.fastener.positions;
  const int N = static_cast<int>(a.size());
  const int NH = 2 * n_harmonics + 1;
  const MovingGrid grid = moving_grid(rail_, W, v, resolved(opt, W, v));
  const int nb = static_cast<int>(grid.b.size());
  MovingSpectrum out;
  out.b = Eigen::Map<const Eigen::VectorXd>(grid.b.data(), nb);
  out.weight = Eigen::Map<const Eigen::VectorXd>(grid.weight.data(), nb);
  out.omega = (W - v * out.b.array()).matrix();
  out.rail.resize(nb, NH);
  out.slab.resize(nb, NH);
  const HarmonicPhases phase(a, L, n_harmonics);
  FloquetPoint fp;
  Eigen::VectorXcd rhs(N), R(N), Sn(NH), ea(N);
  const bool equal_a = is_equally_spaced(a);
  for (int j = 0; j < nb; ++j) {
    const double b = grid.b[j], w = out.omega(j);
    const auto sup = support_->at(w);
    const LatticeSum G(rail_.waves(w), b, L);
    fp.build(G, *sup, a, fastener_stiffness(w), b, true);
    const cd invD0 = rail_.inverse_dynamic_stiffness(b, w);
    fastener_phases(b, a, equal_a, ea);
    rhs = ea * invD0;
    R = fp.lu.solve(rhs);
    rail_harmonics(rail_, b, w, L, ea, R, phase, out.rail.row(j).transpose());
    sup->harmonics(b, R, Sn);
    out.slab.row(j) = Sn.transpose();
  }
  return out;
}

// ----------------------------------------------------------------------------- free waves
std::vector<cd> TrackModel::bloch_wavenumbers(double f) const {
  require_positive("freq", f, "Hz");
  return cell_bloch_wavenumbers(p_, rail_, 2.0 * kPi * f);
}

// ----------------------------------------------------------------------------- decay rates
const std::vector<double>& en15461_distances() {
  static const std::vector<double> d = {0,    0.25, 0.5, 0.75, 1,  1.25, 1.5, 1.75, 2,  2.25,
                                        2.5,  3,    3.5, 4,    5,  6,    7,   8,    10, 12,
                                        16,   20,   24,  30,   36, 42,   48,  54,   66};
  return d;
}

double en15461_decay(const std::vector<double>& x, const std::vector<double>& a2) {
  const std::size_t n = x.size();
  if (n < 2 || a2.size() != n) throw ParameterError("positions", "at least two positions with one magnitude each");
  double sum = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    double dx;
    if (i == 0) dx = 0.5 * (x[1] - x[0]);
    else if (i + 1 == n) dx = x[i] - x[i - 1];
    else dx = 0.5 * (x[i + 1] - x[i - 1]);
    sum += a2[i] / a2[0] * dx;
  }
  return 4.343 / sum;
}

std::vector<double> TrackModel::decay_rate(const std::vector<double>& band_centres, double x_ref, bool slab,
                                           int points_per_band) const {
  require_finite("x_ref", x_ref);
  if (points_per_band < 1 || points_per_band > 1000) throw ParameterError("points_per_band", "an integer in [1, 1000]", points_per_band);
  const double d = mean_spacing();
  std::vector<double> x, xr;
  for (double m : en15461_distances()) {
    x.push_back(m * d);
    xr.push_back(x_ref + m * d);
  }
  std::vector<double> out;
  for (double fc : band_centres) {
    require_positive("band_centres", fc, "Hz");
    // Exact base-10 mid-band frequency of the nominal centre and its band edges x 10^(+-1/20).
    const double nband = std::round(10.0 * std::log10(fc / 1000.0));
    const double fm = 1000.0 * std::pow(10.0, nband / 10.0);
    std::vector<double> a2(x.size(), 0.0);
    for (int i = 0; i < points_per_band; ++i) {
      const double fi = fm * std::pow(10.0, -0.05 + 0.1 * (i + 0.5) / points_per_band);
      const StationaryResult r = slab ? stationary(fi, x_ref, {}, xr) : stationary(fi, x_ref, xr, {});
      const Eigen::VectorXcd& A = slab ? r.slab : r.rail;
      for (std::size_t n = 0; n < x.size(); ++n) a2[n] += std::norm(A(n)) / points_per_band;
    }
    out.push_back(en15461_decay(x, a2));
  }
  return out;
}

// ----------------------------------------------------------------------------- critical speed
double TrackModel::compute_critical_speed() const {
  // Smeared, undamped track: rail (Timoshenko or Euler) on pads s_p per metre, on a support of
  // mass m_s, bending EI_s and foundation k_s per metre. Free waves exp(i(w t - k x)) satisfy
  //   (D_r + s_p)(D_s + s_p) - s_p^2 = 0,  D_s = EI_s k^4 + k_s - m_s w^2.
  // Multiplied by the Timoshenko numerator N_r(x) it is a cubic in x = w^2; the critical speed is
  // the minimum over k of the phase velocity sqrt(x)/k of its real positive roots.
  // Lumped sleepers have no bending, so their branch w^2 -> (k_s + s_p)/m_s is flat and its phase
  // velocity tends to zero without being excitable; for them the classical estimate is used: the
  // rail, carrying the sleeper mass, on the static series stiffness s_p k_s / (s_p + k_s).
  const BeamSection rs = rail_.section();
  const double sp = p_.fastener.stiffness * p_.fastener.positions.size() / p_.cell_length;
  const double ms = support_->smeared_mass(), ks = support_->smeared_stiffness(), eis = support_->smeared_bending();
  const bool lumped = !(eis > 0.0);
  auto min_phase_velocity = [&](double k) {
    // Polynomials in x as coefficient vectors (ascending powers).
    using Poly = std::vector<double>;
    auto mul = [](const Poly& p, const Poly& q) {
      Poly r(p.size() + q.size() - 1, 0.0);
      for (std::size_t i = 0; i < p.size(); ++i)
        for (std::size_t j = 0; j < q.size(); ++j) r[i + j] += p[i] * q[j];
      return r;
    };
    auto add = [](Poly p, const Poly& q, double s) {
      if (q.size() > p.size()) p.resize(q.size(), 0.0);
      for (std::size_t i = 0; i < q.size(); ++i) p[i] += s * q[i];
      return p;
    };
    const double k2 = k * k;
    const double mr = lumped ? rs.rhoA + ms : rs.rhoA;
    Poly Nr, Pr;
    if (rs.shear) {
      Nr = {rs.EI * k2 + rs.kGA, -rs.rhoI};
      Pr = add(mul({rs.kGA * k2, -mr}, Nr), {-rs.kGA * rs.kGA * k2}, 1.0);
    } else {
      Nr = {1.0};
      Pr = {rs.EI * k2 * k2, -mr};
    }
    Poly det;
    if (lumped) {
      det = add(Pr, Nr, sp * ks / (sp + ks));
    } else {
      const Poly Ds_sp = {eis * k2 * k2 + ks + sp, -ms};
      det = add(mul(add(Pr, Nr, sp), Ds_sp), Nr, -sp * sp);
    }
    // Companion matrix of the polynomial.
    int deg = static_cast<int>(det.size()) - 1;
    while (deg > 0 && det[deg] == 0.0) --deg;
    double best = std::numeric_limits<double>::infinity();
    if (deg < 1) return best;
    Eigen::MatrixXd C = Eigen::MatrixXd::Zero(deg, deg);
    for (int i = 1; i < deg; ++i) C(i, i - 1) = 1.0;
    for (int i = 0; i < deg; ++i) C(i, deg - 1) = -det[i] / det[deg];
    const Eigen::VectorXcd roots = Eigen::EigenSolver<Eigen::MatrixXd>(C, false).eigenvalues();
    for (int i = 0; i < roots.size(); ++i) {
      const cd r = roots(i);
      if (r.real() > 0.0 && std::abs(r.imag()) <= 1e-8 * std::abs(r)) best = std::min(best, std::sqrt(r.real()) / k);
    }
    return best;
  };
  double kbest = 0.0, vbest = std::numeric_limits<double>::infinity();
  const int n = 600;
  for (int i = 0; i < n; ++i) {
    const double k = std::pow(10.0, -2.0 + 5.0 * i / (n - 1));
    const double c = min_phase_velocity(k);
    if (c < vbest) {
      vbest = c;
      kbest = k;
    }
  }
  // Golden-section refinement around the grid minimum.
  double lo = kbest / 1.03, hi = kbest * 1.03;
  const double gr = 0.5 * (std::sqrt(5.0) - 1.0);
  for (int it = 0; it < 60; ++it) {
    const double m1 = hi - gr * (hi - lo), m2 = lo + gr * (hi - lo);
    if (min_phase_velocity(m1) < min_phase_velocity(m2)) hi = m2;
    else lo = m1;
  }
  return std::min(vbest, min_phase_velocity(0.5 * (lo + hi)));
}

}  // namespace slabtrack
