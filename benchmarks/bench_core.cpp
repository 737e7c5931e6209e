// Speed of the track core, printed as ratios against brute-force baselines run in the same process
// (absolute times drift on shared machines; ratios are what to compare between runs).
//
//  1. Stationary point receptance, 1000 frequencies: closed-form lattice sums (the product) against
//     the same Floquet solve with the brute-force spectral series, at equal accuracy.
//  2. Moving-load harmonics at one frequency (all harmonics), and the envelope at 65 positions.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <vector>

#include "beam.hpp"
#include "support.hpp"
#include "track.hpp"

using namespace slabtrack;
using Clock = std::chrono::steady_clock;

namespace {

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// The Floquet point receptance with lattice sums from the spectral series truncated at |n| <= n_max
// on a fixed Brillouin-zone grid of M points: the brute-force version of TrackModel::stationary.
cd brute_force_receptance(const TrackParams& p, double f, double x0, long n_max, int M) {
  const Beam rail(rail_section(p.rail));
  const double w = 2 * kPi * f, L = p.cell_length;
  const auto& a = p.fastener.positions;
  const int N = static_cast<int>(a.size());
  const auto sup = make_support(p)->at(w);
  const cd kp = spring_stiffness(p.fastener.stiffness, p.fastener.loss_factor, p.fastener.dashpot, w);
  Eigen::MatrixXcd H, Mx(N, N);
  sup->fastener_matrix(0.0, H);
  Eigen::VectorXcd rhs(N);
  cd sum = 0.0;
  for (int j = 0; j < M; ++j) {
    const double b = -kPi / L + 2 * kPi / L * j / M;
    auto G = [&](double xi) { return lattice_sum_spectral(rail, w, 0.0, xi, b, L, n_max); };
    for (int k = 0; k < N; ++k)
      for (int l = 0; l < N; ++l) Mx(k, l) = G(a[k] - a[l]) + H(k, l);
    Mx.diagonal().array() += 1.0 / kp;
    for (int k = 0; k < N; ++k) rhs(k) = G(a[k] - x0);
    const Eigen::VectorXcd R = Mx.partialPivLu().solve(rhs);
    cd u = G(0.0);
    for (int k = 0; k < N; ++k) u -= R(k) * G(x0 - a[k]);
    sum += u;
  }
  return sum / static_cast<double>(M);
}

}  // namespace

int main() {
  const TrackParams p = TrackParams::default_track();
  const TrackModel model(p);
  const double x0 = 3.55;  // over the middle fastener of the first slab

  // ---- 1. stationary receptance, 1000 frequencies
  std::vector<double> freqs;
  for (int i = 0; i < 1000; ++i) freqs.push_back(10.0 * std::pow(500.0, i / 999.0));
  auto t0 = Clock::now();
  std::vector<cd> fast;
  for (double f : freqs) fast.push_back(model.stationary(f, x0, {x0}, {}).rail(0));
  const double t_fast = seconds_since(t0);
  std::printf("stationary receptance, 1000 frequencies 10-5000 Hz: %.3f s (%.2f ms per frequency)\n", t_fast,
              1e3 * t_fast / 1000);

  // Brute force at equal accuracy, at 1000 Hz: the same Floquet solve on the same Brillouin-zone
  // grid, with the lattice sums from the spectral series. Its truncation error falls like 1/n_max;
  // n_max is doubled until the receptance agrees with the closed form to 1e-4.
  {
    const double f = 1000.0;
    const int M = 64;
    StationaryOptions fixed;
    fixed.min_points = M / 2;  // one doubling: M points exactly
    fixed.max_points = M;
    fixed.rel_tol = 1e300;  // stop at M points: the brute force uses the same fixed grid
    const cd ref = model.stationary(f, x0, {x0}, {}, fixed).rail(0);
    long n = 256;
    cd bf = 0.0;
    double t_bf = 0.0;
    for (; n <= (1L << 16); n *= 2) {
      t0 = Clock::now();
      bf = brute_force_receptance(p, f, x0, n, M);
      t_bf = seconds_since(t0);
      if (std::abs(bf - ref) <= 1e-4 * std::abs(ref)) break;
    }
    t0 = Clock::now();
    const int reps = 20;
    for (int i = 0; i < reps; ++i) model.stationary(f, x0, {x0}, {}, fixed);
    const double t_cf = seconds_since(t0) / reps;
    std::printf("  brute-force spectral series at 1000 Hz, %d zone points: |n| <= %ld reaches %.1e (target 1e-4)\n", M, n,
                std::abs(bf - ref) / std::abs(ref));
    std::printf("  speed-up of the closed form over the brute force at equal accuracy: %.0fx (%.3f ms vs %.0f ms)\n",
                t_bf / t_cf, 1e3 * t_cf, 1e3 * t_bf);
  }

  // ---- 2. moving load at one frequency
  const double v = 83.33;
  for (double f : {200.0, 1000.0, 3000.0}) {
    t0 = Clock::now();
    const MovingResult r = model.moving(v, f, {}, 40);
    const double t_h = seconds_since(t0);
    std::vector<double> ps;
    for (int i = 0; i < 65; ++i) ps.push_back(p.cell_length * i / 65);
    t0 = Clock::now();
    model.moving(v, f, ps, 40);
    const double t_e = seconds_since(t0);
    std::printf("moving load %.0f Hz at %.2f m/s: harmonics |n| <= 40 in %.1f ms (%d wavenumbers); "
                "with the envelope at 65 positions %.1f ms (ratio %.1f)\n",
                f, v, 1e3 * t_h, r.points, 1e3 * t_e, t_e / t_h);
  }
  return 0;
}
