#include "moving_kernel.hpp"

#include <cmath>

namespace slabtrack {

MovingKernel::MovingKernel(const TrackModel& model, double v, const KernelOptions& opt)
    : dt_(opt.dt), L_(model.cell_length()) {
  require_positive("kernel.dt", opt.dt, "s");
  require_positive("kernel.length", opt.length, "s");
  if (opt.phases < 1 || opt.phases > 4096) throw ParameterError("kernel.phases", "an integer in [1, 4096]", opt.phases);
  if (opt.n_harmonics < 0 || opt.n_harmonics > 10000) throw ParameterError("kernel.n_harmonics", "an integer in [0, 10000]", opt.n_harmonics);
  require_range("kernel.taper", opt.taper, 0.0, 1.0, "");
  const int n_lags = static_cast<int>(std::ceil(opt.length / opt.dt));
  int n_fft = 1;
  while (n_fft < 2 * n_lags) n_fft *= 2;
  const double df = 1.0 / (n_fft * opt.dt);
  const double f_max = opt.f_max > 0.0 ? opt.f_max : 0.4 / opt.dt;
  require_range("kernel.f_max", f_max, df, 0.5 / opt.dt, "Hz (at most the Nyquist frequency 1/(2 dt))");
  const int M = static_cast<int>(std::floor(f_max / df));
  const int P = opt.phases, H = opt.n_harmonics;

  // E(phi_j; W_m) from the harmonics: E = sum_n A_n exp(i 2 pi n phi_j / L).
  Eigen::MatrixXcd phase(P, 2 * H + 1);
  for (int j = 0; j < P; ++j)
    for (int n = -H; n <= H; ++n) phase(j, n + H) = std::exp(kI * (2.0 * kPi * n * j / P));
  Eigen::MatrixXcd E(P, M + 1);
  for (int m = 0; m <= M; ++m) {
    const double f = m * df;
    if (m == 0 && v == 0.0) continue;  // filled below from m = 1 (a static force on a standing track)
    const MovingResult r = model.moving(v, f, {}, H, opt.quadrature);
    E.col(m) = phase * r.harmonics;
  }
  if (v == 0.0) E.col(0) = E.col(1).real().cast<cd>();  // the static receptance is real: its low-frequency limit
  // h_i = (1/2pi) sum over +-W of E exp(i W s_i) dW  =  (df) [E_0 + 2 Re sum_{m>=1} w_m E_m exp(i 2 pi m i / n_fft)].
  table_.resize(P, n_lags);
  std::vector<double> w(M + 1, 1.0);
  const int m_taper = static_cast<int>(std::floor(opt.taper * M));
  for (int m = M - m_taper + 1; m <= M; ++m) {
    const double x = static_cast<double>(m - (M - m_taper)) / (m_taper + 1);
    w[m] = 0.5 * (1.0 + std::cos(kPi * x));
  }
  for (int i = 0; i < n_lags; ++i) {
    Eigen::VectorXcd rot(M + 1);
    for (int m = 0; m <= M; ++m) rot(m) = w[m] * std::exp(kI * (2.0 * kPi * m * i / n_fft));
    rot(0) *= 0.5;
    const Eigen::VectorXcd s = E * rot;
    for (int j = 0; j < P; ++j) table_(j, i) = 2.0 * df * s(j).real() * opt.dt;
  }
}

int MovingKernel::phase_index(double x) const {
  const double s = locate(x, L_).s;
  int j = static_cast<int>(std::lround(s / L_ * phases()));
  if (j >= phases()) j -= phases();
  return j;
}

double MovingKernel::convolve(int row, const double* F, int n) const {
  const int m = std::min(n, lags());
  double u = 0.0;
  for (int i = 0; i < m; ++i) u += table_(row, i) * F[i];
  return u;
}

}  // namespace slabtrack
