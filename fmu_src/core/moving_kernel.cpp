#include "moving_kernel.hpp"

#include <atomic>
#include <cmath>
#include <exception>
#include <mutex>
#include <thread>
#include <tuple>
#include <unsupported/Eigen/FFT>

namespace slabtrack {

MovingOptions kernel_quadrature() {
  MovingOptions o;
  o.db = 0.0;  // automatic, from the poles' distance to the real axis
  o.db_scale = 2.0;
  o.b_fine_floor = 10.0;
  o.octaves = 5;
  o.octave_growth = 3.0;
  o.envelopes = false;
  return o;
}

void validate(const KernelOptions& opt) {
  require_range("kernel.dt", opt.dt, 1e-7, 1e-2, "s");
  require_range("kernel.length", opt.length, opt.dt, 10.0, "s (at least one step)");
  if (opt.phases < 1 || opt.phases > 4096) throw ParameterError("kernel.phases", "an integer in [1, 4096]", opt.phases);
  if (opt.n_harmonics < 0 || opt.n_harmonics > 10000)
    throw ParameterError("kernel.n_harmonics", "an integer in [0, 10000]", opt.n_harmonics);
  if (opt.f_max != 0.0)
    require_range("kernel.f_max", opt.f_max, 1.0, 0.5 / opt.dt * (1.0 + 1e-12), "Hz (at most the Nyquist frequency 1/(2 dt), or 0 for it)");
  require_range("kernel.taper", opt.taper, 0.0, 1.0, "");
  if (opt.oversampling < 2 || opt.oversampling > 16)
    throw ParameterError("kernel.oversampling", "an integer in [2, 16]", opt.oversampling);
  require_range("kernel.thin_above", opt.thin_above, 0.0, 1e9, "Hz");
  if (opt.fit_samples < 0 || opt.fit_samples > 256) throw ParameterError("kernel.fit_samples", "an integer in [0, 256]", opt.fit_samples);
  if (opt.threads < 0 || opt.threads > 1024) throw ParameterError("kernel.threads", "an integer in [0, 1024]", opt.threads);
}

namespace {

// Upper clamp of the wavenumber step for the carriers above thin_above (heavily damped there).
constexpr double kThinDbMax = 0.1;

// The lag count: T / dt rounded up to a multiple of 64 (FFT-friendly, vector-friendly).
int lag_count(const KernelOptions& opt) {
  const double n = std::ceil(opt.length / opt.dt - 1e-9);
  return static_cast<int>(std::ceil(n / 64.0) * 64.0);
}

// The fastener nearest x: its index in the cell and its position (in the cell of x or a neighbour).
std::pair<int, double> nearest_fastener(const std::vector<double>& a, double L, double x) {
  const CellPoint c = locate(x, L);
  int best = 0;
  double d = std::numeric_limits<double>::infinity(), pos = 0.0;
  for (int j = -1; j <= 1; ++j)
    for (std::size_t k = 0; k < a.size(); ++k) {
      const double xk = a[k] + (c.cell + j) * L;
      if (std::abs(x - xk) < d) {
        d = std::abs(x - xk);
        best = static_cast<int>(k);
        pos = xk;
      }
    }
  return {best, pos};
}

}  // namespace

MovingKernel::MovingKernel(const TrackModel& model, double v, const KernelOptions& opt, double offset) {
  auto set = build(model, v, opt, {offset});
  *this = *set.front();
}

std::vector<std::shared_ptr<const MovingKernel>> MovingKernel::build(const TrackModel& model, double v, const KernelOptions& opt,
                                                                     const std::vector<double>& offsets) {
  validate(opt);
  if (offsets.empty()) throw ParameterError("offsets", "at least one offset", 0.0);
  for (double xi : offsets)
    if (!std::isfinite(xi) || std::abs(xi) > 1e4) throw ParameterError("offsets", "finite offsets within 10 km", xi);
  const TrackParams& tp = model.params();
  const int Q = static_cast<int>(offsets.size());
  std::vector<std::unique_ptr<MovingKernel>> ks;
  for (int q = 0; q < Q; ++q) {
    ks.emplace_back(new MovingKernel());
    MovingKernel& k = *ks[q];
    k.dt_ = opt.dt;
    k.L_ = model.cell_length();
    k.phi0_ = tp.fastener.positions.front();
    k.fasteners_ = tp.fastener.positions;
    k.phases_ = opt.phases;
    k.lags_ = lag_count(opt);
    k.offset_ = offsets[q];
  }
  const double L_ = model.cell_length(), phi0_ = tp.fastener.positions.front();
  const int lags_ = lag_count(opt);
  const int n_fft = opt.oversampling * lags_;
  const double df = 1.0 / (n_fft * opt.dt);
  const double f_max = opt.f_max > 0.0 ? opt.f_max : 0.5 / opt.dt;
  const int M = std::min(static_cast<int>(std::floor(f_max / df + 1e-9)), n_fft / 2);
  const int P = opt.phases, H = opt.n_harmonics;

  // seat_x[q][j]: the fastener nearest the observer phi_j + offset_q.
  std::vector<double> phis(P);
  std::vector<std::vector<double>> seat_x(Q, std::vector<double>(P));
  for (int j = 0; j < P; ++j) phis[j] = phi0_ + j * L_ / P;
  for (int q = 0; q < Q; ++q) {
    ks[q]->seat_.resize(P);
    for (int j = 0; j < P; ++j) std::tie(ks[q]->seat_[j], seat_x[q][j]) = nearest_fastener(tp.fastener.positions, L_, phis[j] + offsets[q]);
  }
  // phase(j, n) = exp(i 2 pi n (phi_j - phi0) / L) exp(i 2 pi n phi0 / L)
  Eigen::MatrixXcd phase(P, 2 * H + 1);
  for (int j = 0; j < P; ++j)
    for (int n = -H; n <= H; ++n) phase(j, n + H) = std::exp(kI * (2.0 * kPi * n * phis[j] / L_));
  Eigen::VectorXcd nfac(2 * H + 1);  // i 2 pi n v / L
  for (int n = -H; n <= H; ++n) nfac(n + H) = kI * (2.0 * kPi * n * v / L_);

  // E[q][o](j, m): envelopes at the carriers, offset q.
  std::vector<std::vector<Eigen::MatrixXcd>> E(Q, std::vector<Eigen::MatrixXcd>(kKernelOutputs, Eigen::MatrixXcd::Zero(P, M + 1)));
  MovingOptions q = opt.quadrature;
  q.envelopes = false;
  // The rail-seat quantities of a standing track from stationary receptances: the support under
  // fastener k and the pad force k_p (u_rail - u_support) there, for the load at phi_j.
  auto carrier = [&](int m) {
    // A standing track has no moving-load solution at W = 0: its static response is the real part
    // at a frequency far below the track's resonances (>= 30 Hz: (f / f_res)^2 < 1e-4), where the
    // Brillouin-zone sum still converges quickly.
    const bool static_limit = (m == 0 && v == 0.0);
    const double f = static_limit ? std::min(0.3, 0.1 * df) : m * df;
    const double W = 2.0 * kPi * f;
    if (v == 0.0) {
      const cd kp = spring_stiffness(tp.fastener.stiffness, tp.fastener.loss_factor, tp.fastener.dashpot, W);
      StationaryOptions so;
      so.rel_tol = 1e-6;
      for (int iq = 0; iq < Q; ++iq)
        for (int j = 0; j < P; ++j) {
          const double xs = seat_x[iq][j];
          const StationaryResult r = model.stationary(f, phis[j], {phis[j] + offsets[iq], xs}, {xs}, so);
          cd u = r.rail(0), us = r.slab(0), pad = kp * (r.rail(1) - r.slab(0));
          if (static_limit) u = u.real(), us = us.real(), pad = pad.real();
          E[iq][0](j, m) = u;
          E[iq][1](j, m) = kI * W * u;
          E[iq][2](j, m) = us;
          E[iq][3](j, m) = pad;
        }
      return;
    }
    MovingOptions qm = q;
    if (opt.thin_above > 0.0 && f > opt.thin_above) qm.db_max = kThinDbMax;
    const std::vector<MovingResult> rs = Q == 1 && offsets[0] == 0.0 ? std::vector<MovingResult>{model.moving(v, f, phis, H, qm)}
                                                                     : model.moving_offsets(v, f, phis, offsets, H, qm);
    for (int iq = 0; iq < Q; ++iq) {
      const MovingResult& r = rs[iq];
      E[iq][0].col(m) = phase * r.harmonics;
      E[iq][1].col(m) = phase * ((kI * W + nfac.array()) * r.harmonics.array()).matrix();
      E[iq][2].col(m) = r.slab_seat;
      E[iq][3].col(m) = r.pad;
    }
  };
  // The carriers solved: all up to thin_above, every 2nd up to 2.5 thin_above, every 4th above (the
  // Kelvin-Voigt damping grows with frequency, so E is smooth there), and the last one; the others
  // are interpolated (cubic, through the four nearest solved carriers).
  std::vector<int> solve;
  for (int m = 0; m <= M; ++m) {
    const double f = m * df;
    const int stride = (opt.thin_above <= 0.0 || f <= opt.thin_above) ? 1 : (f <= 2.5 * opt.thin_above ? 2 : 4);
    if (m % stride == 0 || m == M) solve.push_back(m);
  }
  const int n_solve = static_cast<int>(solve.size());
  const int hw = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  const int n_threads = std::max(1, std::min(opt.threads > 0 ? opt.threads : hw, n_solve));
  std::atomic<int> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto worker = [&]() {
    for (int k = next++; k < n_solve; k = next++) {
      try {
        carrier(solve[k]);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        next = n_solve;
      }
    }
  };
  if (n_threads == 1) {
    worker();
  } else {
    std::vector<std::thread> pool;
    for (int t = 0; t < n_threads; ++t) pool.emplace_back(worker);
    for (auto& t : pool) t.join();
  }
  if (error) std::rethrow_exception(error);
  for (int k = 0; k + 1 < n_solve; ++k)
    for (int m = solve[k] + 1; m < solve[k + 1]; ++m) {
      // Lagrange weights through solve[k-1 .. k+2] (clipped to the ends).
      const int lo = std::max(0, k - 1), hi = std::min(n_solve - 1, k + 2);
      for (auto& Eq : E)
        for (int o = 0; o < kKernelOutputs; ++o) Eq[o].col(m).setZero();
      for (int a = lo; a <= hi; ++a) {
        double w = 1.0;
        for (int b = lo; b <= hi; ++b)
          if (b != a) w *= static_cast<double>(m - solve[b]) / (solve[a] - solve[b]);
        for (auto& Eq : E)
          for (int o = 0; o < kKernelOutputs; ++o) Eq[o].col(m) += w * Eq[o].col(solve[a]);
      }
    }
  for (auto& k : ks) k->carriers_solved_ = n_solve;

  // The discrete kernel for a force that is piecewise linear between the samples (first-order
  // hold): c_i = int h(s) Lambda(s/dt - i) ds, Lambda the unit hat, i.e.
  //   c_i = (1/2pi) int E(W) sinc^2(W dt/2) exp(i W i dt) dW        (causal whenever h is).
  // h starts with a jump at s = 0 (a point-loaded rail: h(0+) = 1/Z) and, where a dashpot sits
  // under the contact, a delta. Truncating E at f_max would smear both over s < 0, so they are
  // taken out first: E = J / (beta + i W) + D + E_r, with J and D fitted (least squares) to the
  // s < 0 part of the plain band-limited transform, where nothing else lives. The jump and the
  // delta then enter through their exact hat integrals, and only the smooth remainder E_r, which
  // falls faster than 1/W, goes through the FFT (with the hat's sinc^2 and a raised-cosine taper
  // over the top fraction of [0, f_max]).
  std::vector<double> taper(M + 1, 1.0), hat(M + 1, 1.0);
  const int m_taper = static_cast<int>(std::floor(opt.taper * M));
  for (int m = M - m_taper + 1; m <= M; ++m) {
    const double x = static_cast<double>(m - (M - m_taper)) / (m_taper + 1);
    taper[m] = 0.5 * (1.0 + std::cos(kPi * x));
  }
  for (int m = 1; m <= M; ++m) {
    const double x = kPi * m * df * opt.dt;  // W dt / 2
    hat[m] = std::pow(std::sin(x) / x, 2);
  }
  const double beta = 2.0 * kPi * f_max / 8.0;
  auto jump_shape = [&](int m) { return 1.0 / (beta + kI * (2.0 * kPi * m * df)); };
  Eigen::FFT<double> fft;
  fft.SetFlag(Eigen::FFT<double>::HalfSpectrum);
  std::vector<std::complex<double>> X(n_fft / 2 + 1);
  auto inverse = [&](std::vector<double>& out) {
    if (M == n_fft / 2) X[M] = X[M].real();  // the Nyquist bin of a real sequence is real
    fft.inv(out, X);
  };
  // The band-limited unit jump and unit delta: the shapes to fit on s < 0.
  std::vector<double> sj(n_fft), sd(n_fft), c(n_fft);
  std::fill(X.begin(), X.end(), cd(0.0));
  for (int m = 0; m <= M; ++m) X[m] = taper[m] * jump_shape(m);
  inverse(sj);
  std::fill(X.begin(), X.end(), cd(0.0));
  for (int m = 0; m <= M; ++m) X[m] = taper[m];
  inverse(sd);
  const int n_fit = std::min(opt.fit_samples, n_fft - lags_);
  Eigen::MatrixXd S(n_fit, 2);
  for (int r = 0; r < n_fit; ++r) {
    S(r, 0) = sj[n_fft - n_fit + r];
    S(r, 1) = sd[n_fft - n_fit + r];
  }
  const auto S_qr = S.colPivHouseholderQr();
  // Hat integrals of exp(-beta s) H(s): c_0 = dt (x - 1 + e^-x) / x^2, c_i = dt e^(-x i) 2 (cosh x - 1) / x^2.
  const double xb = beta * opt.dt;
  const double c0_jump = opt.dt * (xb - 1.0 + std::exp(-xb)) / (xb * xb);
  const double ci_jump = opt.dt * 2.0 * (std::cosh(xb) - 1.0) / (xb * xb);

  Eigen::VectorXd rhs(n_fit);
  for (int iq = 0; iq < Q; ++iq) {
    std::vector<double>& data_ = ks[iq]->data_;
    data_.assign(static_cast<std::size_t>(kKernelOutputs) * P * lags_, 0.0);
    for (int o = 0; o < kKernelOutputs; ++o)
      for (int j = 0; j < P; ++j) {
        std::fill(X.begin(), X.end(), cd(0.0));
        for (int m = 0; m <= M; ++m) X[m] = taper[m] * E[iq][o](j, m);
        inverse(c);
        for (int r = 0; r < n_fit; ++r) rhs(r) = c[n_fft - n_fit + r];
        const Eigen::Vector2d JD = n_fit >= 2 ? Eigen::Vector2d(S_qr.solve(rhs)) : Eigen::Vector2d::Zero();
        std::fill(X.begin(), X.end(), cd(0.0));
        for (int m = 0; m <= M; ++m) X[m] = taper[m] * hat[m] * (E[iq][o](j, m) - JD(0) * jump_shape(m) - JD(1));
        inverse(c);
        // What the fit left at s < 0 (small now) is folded onto lags 0..2 with its moments 0..2
        // kept (x0 + x1 + x2 = m0, x1 + 2 x2 = m1, x1 + 4 x2 = m2), so the static response is exact.
        double m0 = 0.0, m1 = 0.0, m2 = 0.0;
        for (int i = n_fft - n_fit; i < n_fft; ++i) {
          const double si = -(n_fft - i);
          m0 += c[i];
          m1 += si * c[i];
          m2 += si * si * c[i];
        }
        const double x2 = 0.5 * (m2 - m1), x1 = m1 - 2.0 * x2;
        c[0] += m0 - x1 - x2;
        c[1] += x1;
        c[2] += x2;
        double* dst = data_.data() + (static_cast<std::size_t>(o) * P + j) * lags_;
        for (int i = 0; i < lags_; ++i) dst[i] = c[i] + JD(0) * (i == 0 ? c0_jump : ci_jump * std::exp(-xb * i));
        dst[0] += JD(1);
      }
    E[iq].clear();  // what this offset needed: free it for the next
  }
  std::vector<std::shared_ptr<const MovingKernel>> out;
  for (auto& k : ks) out.push_back(std::make_shared<const MovingKernel>(std::move(*k)));
  return out;
}

MovingKernel::MovingKernel(double dt, double cell_length, double phase_origin, int phases, int lags,
                           std::vector<double> data, std::vector<int> seat, std::vector<double> fasteners, double offset)
    : dt_(dt), L_(cell_length), phi0_(phase_origin), offset_(offset), phases_(phases), lags_(lags), data_(std::move(data)),
      seat_(std::move(seat)), fasteners_(std::move(fasteners)) {
  if (!(dt > 0.0) || !(cell_length > 0.0) || !std::isfinite(offset) || phases < 1 || lags < 1 || fasteners_.empty() ||
      data_.size() != static_cast<std::size_t>(kKernelOutputs) * phases * lags || seat_.size() != static_cast<std::size_t>(phases))
    throw NumericalError("moving kernel: inconsistent sizes in a stored kernel");
  for (int k : seat_)
    if (k < 0 || k >= static_cast<int>(fasteners_.size())) throw NumericalError("moving kernel: bad fastener index in a stored kernel");
}

MovingKernel::Phase MovingKernel::phase(double x) const {
  double s = (x - phi0_) / L_ * phases_;
  s -= std::floor(s / phases_) * phases_;  // [0, P)
  Phase p;
  p.j = static_cast<int>(std::floor(s));
  if (p.j >= phases_) p.j = phases_ - 1;
  if (p.j < 0) p.j = 0;
  p.frac = std::min(std::max(s - p.j, 0.0), 1.0);
  p.j1 = p.j + 1 == phases_ ? 0 : p.j + 1;
  p.seat = nearest_fastener(fasteners_, L_, x + offset_).first;
  return p;
}

MovingKernel::Blend MovingKernel::blend(KernelOutput o, const Phase& ph) const {
  const bool seat_output = o == KernelOutput::SlabDisplacement || o == KernelOutput::PadForce;
  if (!seat_output || seat_[ph.j] == seat_[ph.j1]) return {ph.j, ph.j1, ph.frac};
  // The nearest fastener changes between the two samples: extrapolate from the two samples of the
  // contact's own fastener on its side of the switch.
  const int jm = ph.j == 0 ? phases_ - 1 : ph.j - 1, jp = ph.j1 + 1 == phases_ ? 0 : ph.j1 + 1;
  if (seat_[ph.j] == ph.seat) return seat_[jm] == ph.seat ? Blend{jm, ph.j, 1.0 + ph.frac} : Blend{ph.j, ph.j, 0.0};
  if (seat_[ph.j1] == ph.seat) return seat_[jp] == ph.seat ? Blend{ph.j1, jp, ph.frac - 1.0} : Blend{ph.j1, ph.j1, 0.0};
  return ph.frac < 0.5 ? Blend{ph.j, ph.j, 0.0} : Blend{ph.j1, ph.j1, 0.0};
}

namespace {
inline double dot(const double* a, const double* b, int n) {
  return Eigen::Map<const Eigen::VectorXd>(a, n).dot(Eigen::Map<const Eigen::VectorXd>(b, n));
}
}  // namespace

double MovingKernel::convolve_from(KernelOutput o, const Phase& ph, int first, const double* F, int n) const {
  const int m = std::max(0, std::min(n, lags_ - first));
  if (m == 0) return 0.0;
  const Blend b = blend(o, ph);
  const double a = dot(row(o, b.a) + first, F, m);
  if (b.w == 0.0) return a;
  return a + b.w * (dot(row(o, b.b) + first, F, m) - a);
}

double MovingKernel::convolve_from(KernelOutput o, const Phase& ph, int first, const float* F, int n, const float* rows_f) const {
  const int m = std::max(0, std::min(n, lags_ - first));
  if (m == 0) return 0.0;
  const Blend b = blend(o, ph);
  auto rowf = [&](int j) { return rows_f + (static_cast<std::size_t>(o) * phases_ + j) * lags_ + first; };
  using V = Eigen::Map<const Eigen::VectorXf>;
  const double a = V(rowf(b.a), m).dot(V(F, m));
  if (b.w == 0.0) return a;
  return a + b.w * (static_cast<double>(V(rowf(b.b), m).dot(V(F, m))) - a);
}

double MovingKernel::feedthrough(KernelOutput o, const Phase& ph) const {
  const Blend b = blend(o, ph);
  return row(o, b.a)[0] + b.w * (row(o, b.b)[0] - row(o, b.a)[0]);
}

}  // namespace slabtrack
