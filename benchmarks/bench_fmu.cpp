// Speed of the FMU's time stepping, printed as ratios against baselines run in the same process
// (absolute times drift on shared machines):
//  1. initialization: the default kernel built cold, and loaded from the disk cache;
//  2. one internal step (one force sample in, all four outputs out) of the TrackUnit against a
//     naive direct convolution (a deque history, nearest phase row, modulo indexing), and against
//     the step alone (outputs asked for only at communication points);
//  3. one internal step of a unit with 4 coupled contacts (the wheels of a car on one rail: 16
//     pair kernels, 9 distinct offsets) against one uncoupled step (the aim: at most 16x).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <cstdlib>
#include <string>
#include <thread>
#include <unistd.h>

#include "kernel_cache.hpp"
#include "track_unit.hpp"

using namespace slabtrack;
using Clock = std::chrono::steady_clock;

namespace {
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// The textbook convolution: y_k = sum_i c_i(phi_k) F_(k-i), nearest phase row, history in a deque.
struct Naive {
  const MovingKernel& K;
  std::deque<double> hist;
  explicit Naive(const MovingKernel& k) : K(k) {}
  double step(double F, double x, double out[4]) {
    hist.push_front(F);
    if (static_cast<int>(hist.size()) > K.lags()) hist.pop_back();
    const MovingKernel::Phase ph = K.phase(x);
    const int j = ph.frac < 0.5 ? ph.j : ph.j1;
    for (int o = 0; o < kKernelOutputs; ++o) {
      const double* c = K.row(static_cast<KernelOutput>(o), j);
      double y = 0.0;
      for (std::size_t i = 0; i < hist.size(); ++i) y += c[i] * hist[i];
      out[o] = y;
    }
    return out[0];
  }
};
}  // namespace

int main(int argc, char** argv) {
  const double v = 83.33;
  const TrackParams tp = kelvin_voigt_equivalent(TrackParams::default_track(), 500.0);
  const TrackModel model(tp);
  KernelOptions opt;  // the FMU defaults: dt 1e-4 s, T 0.1 s, 200 phases, 60 harmonics
  if (argc > 1) opt.dt = std::atof(argv[1]);

  // ---- 1. initialization
  auto t0 = Clock::now();
  const MovingKernel built(model, v, opt);
  const double t_cold = since(t0);
  const std::string dir = "/tmp/slabtrack-bench-" + std::to_string(::getpid());
  std::system(("mkdir -p " + dir).c_str());
  const std::string key = kernel_key(tp, v, opt);
  save_kernel(dir, key, built);
  t0 = Clock::now();
  const auto loaded = load_kernel(dir, key);
  const double t_cache = since(t0);
  std::system(("rm -rf " + dir).c_str());
  std::printf("initialization, default kernel (%d phases x %d lags, dt %g s, speed %g m/s, %u threads):\n", built.phases(),
              built.lags(), opt.dt, v, std::max(1u, std::thread::hardware_concurrency()));
  std::printf("  cold build %.2f s (%d carriers solved); from the disk cache %.4f s (%.0fx faster)\n", t_cold,
              built.carriers_solved(), t_cache, t_cold / t_cache);

  // ---- 2. internal steps
  auto kernel = std::make_shared<const MovingKernel>(*loaded);
  const int n = 200000;
  const double dt = opt.dt, w = 2 * kPi * 200.0;
  double sink = 0.0;
  // Per internal step: a force sample in; all four outputs read every `every` steps.
  auto run_unit = [&](int every) {
    TrackUnit u(kernel, v, 0.01);
    u.set_position(0.0);
    const auto start = Clock::now();
    for (int k = 0; k < n; ++k) {
      u.step(k * dt, dt);
      u.set_force(1e4 * std::cos(w * (k + 1) * dt));
      u.set_position(v * (k + 1) * dt);
      if (k % every == 0) {
        const UnitOutputs y = u.outputs();
        sink += y.rail_displacement + y.rail_velocity + y.slab_displacement + y.pad_force;
      }
    }
    return since(start) / n;
  };
  const double t_unit = run_unit(1);
  const double t_step_only = run_unit(50);
  Naive naive(*kernel);
  double out[4];
  t0 = Clock::now();
  const int n_naive = 20000;
  for (int k = 0; k < n_naive; ++k) sink += naive.step(1e4 * std::cos(w * k * dt), v * k * dt, out);
  const double t_naive = since(t0) / n_naive;
  std::printf("internal step, force in and all four outputs out (%d lags):\n", kernel->lags());
  std::printf("  TrackUnit %.2f us; naive direct convolution %.2f us: %.1fx faster\n", 1e6 * t_unit, 1e6 * t_naive, t_naive / t_unit);
  std::printf("  (TrackUnit with all outputs asked for every step, as at a communication step of one internal step;\n"
              "   %.3f us when the outputs are read every 50 steps)\n", 1e6 * t_step_only);
  std::printf("  real-time factor of the unit alone at dt = %g s: %.0f\n", dt, dt / t_unit);

  // ---- 3. four coupled contacts
  // The timing does not depend on the kernel values: the 9 offset kernels reuse the loaded
  // kernel's numbers (with their own offsets and seats), so no 9-offset build is needed here.
  {
    const std::vector<double> wheels = {0.0, 2.5, 17.5, 20.0};
    ContactKernels ck;
    ck.wheel_offsets = wheels;
    const std::vector<double> offs = pair_offsets(wheels, ck.pair);
    for (double xi : offs)
      ck.kernels.push_back(std::make_shared<const MovingKernel>(kernel->dt(), kernel->cell_length(), kernel->phase_origin(),
                                                                kernel->phases(), kernel->lags(), kernel->data(), kernel->seats(),
                                                                kernel->fasteners(), xi));
    TrackUnit u4(ck, v, 0.01);
    TrackUnit u1(kernel, v, 0.01);
    u4.set_position(0.0);
    u1.set_position(0.0);
    auto run = [&](TrackUnit& u, int m) {
      const auto start = Clock::now();
      for (int k = 0; k < m; ++k) {
        u.step(k * dt, dt);
        for (int c = 0; c < u.contacts(); ++c) u.set_force(c, 1e4 * std::cos(w * (k + 1) * dt + c));
        u.set_position(v * (k + 1) * dt);
        for (int c = 0; c < u.contacts(); ++c) {
          const UnitOutputs y = u.outputs(c);
          sink += y.rail_displacement + y.rail_velocity + y.slab_displacement + y.pad_force;
        }
      }
      return since(start) / m;
    };
    const double t1 = run(u1, 50000), t4 = run(u4, 20000);
    std::printf("internal step, 4 coupled contacts (wheels 0, 2.5, 17.5, 20 m; %zu offset kernels), all outputs of all contacts:\n",
                offs.size());
    std::printf("  %.2f us against %.2f us for one uncoupled contact: %.1fx (aim <= 16x; 4 separate instances: 4x)\n", 1e6 * t4,
                1e6 * t1, t4 / t1);
  }
  std::printf("(checksum %.3e)\n", sink);
  return 0;
}
