// Unit tests of the numerical core against closed forms and brute-force versions of the fast
// algorithms. Tolerances are named once, with the reason for each value.
#include <gtest/gtest.h>

#include <cmath>

#include "beam.hpp"
#include "cell.hpp"
#include "quadrature.hpp"
#include "support.hpp"
#include "track.hpp"

using namespace slabtrack;

namespace {

// The spectral series of a Timoshenko beam converges like n^-2; with 2e5 terms its truncation error
// is about 1e-7 relative, so the closed form must agree to 1e-6 (the requirement).
constexpr double kLatticeTol = 1e-6;
// Closed-form identities evaluated in double precision (a few digits lost to cancellation).
constexpr double kIdentityTol = 1e-8;
// A 40-point Gauss rule per wavelength-sized panel integrates the smooth slab field to ~1e-10.
constexpr double kQuadratureTol = 1e-7;

double rel(cd a, cd b) { return std::abs(a - b) / std::max(std::abs(b), 1e-300); }

Beam default_rail(bool shear = true) {
  RailParams r;
  r.timoshenko = shear;
  return Beam(rail_section(r));
}

}  // namespace

TEST(Beam, GreenSatisfiesDynamicStiffnessInverseFourier) {
  // g(x) = (1/2pi) int exp(i b x) / D(b) db; check g(0.4 m) by direct numerical integration for the
  // Euler rail (integrand decays like b^-4, so a wide trapezoid converges).
  const Beam rail = default_rail(false);
  const double w = 2 * kPi * 700.0;
  const cd s(5e7, 1e7);
  const Waves wv = rail.waves(w, s);
  const double x = 0.4, h = 1e-3, B = 2000.0;
  cd sum = 0.0;
  for (double b = -B; b <= B; b += h) sum += std::exp(kI * (b * x)) / rail.dynamic_stiffness(b, w, s) * h;
  sum /= 2 * kPi;
  EXPECT_LT(rel(green(wv, x), sum), 1e-6);
}

TEST(Beam, TimoshenkoTendsToEulerForStiffShear) {
  RailParams r;
  BeamSection t = rail_section(r), e = t;
  e.shear = false;
  t.kGA *= 1e8;
  t.rhoI = 0.0;
  const double w = 2 * kPi * 1000.0;
  const cd gt = green(Beam(t).waves(w, 1e8), 0.3), ge = green(Beam(e).waves(w, 1e8), 0.3);
  EXPECT_LT(rel(gt, ge), 1e-6);
}

TEST(Lattice, ClosedFormEqualsSpectralSeries) {
  const double L = 6.5;
  for (bool shear : {true, false}) {
    const Beam rail = default_rail(shear);
    for (double f : {50.0, 480.0, 2500.0}) {
      const double w = 2 * kPi * f;
      const Waves wv = rail.waves(w);
      for (double b : {-0.3, 0.11, 0.45}) {
        const LatticeSum G(wv, b, L);
        for (double xi : {0.0, 0.65, 3.1, -2.2, 13.4}) {
          // Richardson in the truncation: the series' tail is ~C/n_max at xi = 0 (mod L).
          const cd s1 = lattice_sum_spectral(rail, w, 0.0, xi, b, L, 100000);
          const cd s2 = lattice_sum_spectral(rail, w, 0.0, xi, b, L, 200000);
          const cd spectral = 2.0 * s2 - s1;
          EXPECT_LT(rel(G(xi), spectral), kLatticeTol) << "shear=" << shear << " f=" << f << " b=" << b << " xi=" << xi;
        }
      }
    }
  }
}

TEST(Lattice, FloquetShift) {
  const Beam rail = default_rail();
  const Waves wv = rail.waves(2 * kPi * 300.0);
  const LatticeSum G(wv, 0.37, 6.5);
  EXPECT_LT(rel(G(1.2 + 6.5), G.z() * G(1.2)), kIdentityTol);
  EXPECT_LT(rel(G(1.2 - 2 * 6.5), G(1.2) / (G.z() * G.z())), kIdentityTol);
}

TEST(Slab, FreeFreeEquilibriumAndReciprocity) {
  // Integrating the beam equation over the free slab: int (s - m w^2) w dy = 1 and
  // int (s - m w^2) w (y - y0) dy = 0 (free ends carry no shear and no moment).
  SlabParams sp;
  const Beam slab(slab_section(sp));
  const double Ls = sp.length;
  const GaussRule g = gauss_legendre(40);
  for (double f : {20.0, 218.0, 900.0}) {
    const double w = 2 * kPi * f;
    const cd s(1.2e9, 0.24e9);
    const FreeFreeSlab ff(slab, Ls, s, w);
    const double y0 = 1.7;
    cd force = 0.0, moment = 0.0;
    const int panels = 64;
    for (int p = 0; p < panels; ++p) {
      const double a = Ls * p / panels, b = Ls * (p + 1) / panels;
      for (std::size_t i = 0; i < g.x.size(); ++i) {
        const double y = a + (b - a) * g.x[i];
        const cd u = ff.receptance(y, y0) * (s - slab.section().rhoA * w * w) * (b - a) * g.w[i];
        force += u;
        moment += u * (y - y0);
      }
    }
    EXPECT_LT(std::abs(force - 1.0), kQuadratureTol) << f;
    EXPECT_LT(std::abs(moment), kQuadratureTol * Ls) << f;
    EXPECT_LT(rel(ff.receptance(0.3, 4.2), ff.receptance(4.2, 0.3)), kIdentityTol);
  }
}

TEST(Segment, StiffnessIsSymmetricAndMatchesStatics) {
  // A Timoshenko cantilever of length l under a tip force P: deflection P l^3/(3EI) + P l/kGA.
  const Beam rail = default_rail();
  const double l = 0.65;
  const Eigen::Matrix4cd K = segment_stiffness(rail, l, 2 * kPi * 1.0, 0.0);
  EXPECT_LT((K - K.transpose()).norm() / K.norm(), kIdentityTol);
  // Clamp node 0, force at node 1: solve the 2x2 block.
  const Eigen::Matrix2cd K11 = K.bottomRightCorner(2, 2);
  const Eigen::Vector2cd d = K11.inverse() * Eigen::Vector2cd(1.0, 0.0);
  const BeamSection& s = rail.section();
  const double expected = l * l * l / (3 * s.EI) + l / s.kGA;
  const cd hysteretic_expected = expected / cd(1.0, s.loss_factor);  // E and G carry (1 + i eta)
  EXPECT_LT(rel(d(0), hysteretic_expected), 1e-5);  // dynamic correction (f/437 Hz)^2 ~ 5e-6
}

TEST(Track, ValidationNamesTheParameter) {
  TrackParams p = TrackParams::default_track();
  p.fastener.stiffness = -1.0;
  try {
    TrackModel m(p);
    FAIL() << "negative stiffness accepted";
  } catch (const ParameterError& e) {
    EXPECT_EQ(e.field(), "fastener.stiffness");
  }
  p = TrackParams::default_track();
  p.fastener.positions.back() = 6.6;  // beyond the 6.45 m slab
  EXPECT_THROW(TrackModel{p}, ParameterError);
  const TrackModel m(TrackParams::default_track());
  EXPECT_THROW(m.moving(2 * m.critical_speed(), 100.0, {0.0}, 2), ParameterError);
  EXPECT_THROW(m.stationary(std::nan(""), 0.0, {0.0}, {}), ParameterError);
}

TEST(Track, ReciprocityOfStationaryReceptance) {
  const TrackModel m(TrackParams::default_track());
  for (double f : {63.0, 400.0, 1500.0}) {
    const cd a = m.stationary(f, 1.0, {4.7}, {}).rail(0);
    const cd b = m.stationary(f, 4.7, {1.0}, {}).rail(0);
    EXPECT_LT(rel(a, b), 1e-7) << f;
  }
}

TEST(Track, MovingLoadAtZeroSpeedEqualsStationary) {
  const TrackModel m(TrackParams::default_track());
  for (double f : {100.0, 950.0}) {
    const std::vector<double> ps = {0.3, 0.625, 3.55};
    const MovingResult r = m.moving(0.0, f, ps, 0);
    for (std::size_t i = 0; i < ps.size(); ++i) {
      const cd st = m.stationary(f, ps[i], {ps[i]}, {}).rail(0);
      EXPECT_LT(rel(r.rail(i), st), 1e-4) << "f=" << f << " p=" << ps[i];
    }
  }
}

TEST(Decay, En15461FormulaOnAnExponential) {
  // |A(x)|^2 = exp(-2 g x) on the standard grid: the weighted sum approximates the integral
  // (1 - exp(-2 g x_max)) / (2 g), so DR -> 8.686 g / (1 - exp(-2 g x_max)). The grid is coarse far
  // away (up to 12 bays), where the weights are small: 2 % covers the quadrature error for g <= 0.5/m.
  const double d = 0.65;
  std::vector<double> x;
  for (double m : en15461_distances()) x.push_back(m * d);
  for (double g : {0.1, 0.5}) {
    std::vector<double> a2;
    for (double xi : x) a2.push_back(std::exp(-2 * g * xi));
    const double expected = 8.686 * g / (1 - std::exp(-2 * g * x.back()));
    EXPECT_NEAR(en15461_decay(x, a2) / expected, 1.0, 0.02) << g;
  }
  // Slow decay: the far, coarse points dominate; check the standard's weights written out by hand:
  // dx_0 = (x_1 - x_0)/2, dx_n = (x_{n+1} - x_{n-1})/2, dx_last = x_last - x_{last-1}.
  const double g = 0.02;
  double sum = 0.0;
  for (std::size_t n = 0; n < x.size(); ++n) {
    const double dx = n == 0 ? 0.5 * (x[1] - x[0]) : (n + 1 == x.size() ? x[n] - x[n - 1] : 0.5 * (x[n + 1] - x[n - 1]));
    sum += std::exp(-2 * g * x[n]) * dx;
  }
  std::vector<double> a2;
  for (double xi : x) a2.push_back(std::exp(-2 * g * xi));
  EXPECT_NEAR(en15461_decay(x, a2), 4.343 / sum, 1e-12);
}

TEST(Cell, StopBandStartsAtThePinnedPinnedFrequency) {
  // Undamped Timoshenko rail on stiff discrete supports: below the pinned-pinned frequency a wave
  // propagates (Im q = 0), just above it every wave is attenuated (first stop band). Closed form:
  // lower root of m rhoI w^4 - [(kGA rhoI + m EI)(pi/d)^2 + m kGA] w^2 + kGA EI (pi/d)^4 = 0.
  TrackParams p = TrackParams::default_track();
  p.support = SupportType::Sleepers;
  p.rail.loss_factor = 0.0;
  p.fastener.loss_factor = 0.0;
  p.sleeper.ballast_loss_factor = 0.0;
  p.fastener.positions = {0.325};
  p.cell_length = 0.65;
  const BeamSection s = rail_section(p.rail);
  const double k = kPi / p.cell_length;
  const double A = s.rhoA * s.rhoI, B = -((s.kGA * s.rhoI + s.rhoA * s.EI) * k * k + s.rhoA * s.kGA),
               C = s.kGA * s.EI * k * k * k * k;
  const double w2 = (-B - std::sqrt(B * B - 4 * A * C)) / (2 * A);
  const double fpp = std::sqrt(w2) / (2 * kPi);
  EXPECT_NEAR(fpp, 945.0, 3.0);  // PHYSICS_NOTES 3.2: 945 Hz for kappa = 0.4, d = 0.65 m
  const TrackModel m(p);
  const auto below = m.bloch_wavenumbers(0.99 * fpp);
  const auto above = m.bloch_wavenumbers(1.005 * fpp);
  EXPECT_LT(std::abs(below[0].imag()), 1e-6);        // a propagating wave
  EXPECT_GT(std::abs(above[0].imag()), 1e-3);        // all attenuated in the stop band
  EXPECT_NEAR(std::abs(below[0].real()), kPi / p.cell_length, 0.2);  // near the zone edge
}

TEST(Track, TranslationByWholeCellsIncludingMidGapPoints) {
  // u(x + jL; x0 + jL) = u(x; x0). A slab point exactly mid-gap (6.475 m) takes the slab behind it,
  // whatever rounding x - j L suffers in cell j.
  const TrackModel m(TrackParams::default_track());
  const double L = m.cell_length();
  for (double f : {250.0, 1000.0}) {
    const auto a = m.stationary(f, 3.225, {4.0}, {6.475, 2.0});
    for (int j : {-1, 2, 3}) {
      const auto b = m.stationary(f, 3.225 + j * L, {4.0 + j * L}, {6.475 + j * L, 2.0 + j * L});
      EXPECT_LT(std::abs(a.rail(0) - b.rail(0)), 1e-8 * std::abs(a.rail(0)));
      for (int i = 0; i < 2; ++i) EXPECT_LT(std::abs(a.slab(i) - b.slab(i)), 1e-7 * std::abs(a.slab(i))) << f << " " << j;
    }
  }
}

TEST(Numerics, NoUnderflowForStronglyEvanescentWaves) {
  // |Im q| Ls ~ 10^3: the factors exp(-i q y) would underflow; the results must stay finite and
  // agree with the direct exponentials.
  SlabParams sp;
  const Beam slab(slab_section(sp));
  for (double w : {1e6, 4e6}) {  // |Im q| Ls ~ 440 and ~ 870: the factor path and the direct path
    const FreeFreeSlab ff(slab, sp.length, cd(1.2e9, 0.24e9), w);
    for (double y : {0.3, 6.15}) {
      const cd u = ff.receptance(y, 6.15);
      EXPECT_TRUE(std::isfinite(u.real()) && std::isfinite(u.imag())) << w << " " << y;
    }
  }
  const Beam rail = default_rail();
  const Waves wv = rail.waves(4e6);
  const LatticeSum G(wv, 0.3, 6.5);
  const cd g1 = G.between(G.point(6.2), G.point(0.3)), g2 = G(6.2 - 0.3);
  EXPECT_LT(rel(g1, g2), kIdentityTol);
}

TEST(Track, FastenerAtTheCellEndIsRefused) {
  TrackParams p = TrackParams::default_track();
  p.cell_length = p.slab.length;  // no gap
  p.fastener.positions.back() = p.slab.length;
  EXPECT_THROW(TrackModel{p}, ParameterError);
}

#include "moving_kernel.hpp"

// The kernel's rail envelope is the harmonic sum |n| <= 60, which converges like n^-2 at the fastener
// kinks (~0.3 % there, tests/python/test_track_physics.py), plus the kernel quadrature (~1e-3), the
// phase interpolation and the kernel truncation at T = 0.1 s.
constexpr double kKernelTol = 6e-3;

TEST(Kernel, ConvolutionReproducesTheMovingLoadEnvelope) {
  // The Kelvin-Voigt track (a causal kernel): a harmonic force between the carriers, fed through
  // y_k = sum_i c_i(phi_k) F_{k-i} with the contact moving at v, must give Re(E(phi_k; W) e^{iWt_k})
  // for the rail displacement and for the rail-seat outputs (pad force, support displacement).
  const TrackModel model(kelvin_voigt_equivalent(TrackParams::default_track(), 500.0));
  const double v = 50.0, f = 213.0, W = 2 * kPi * f;
  KernelOptions o;
  o.dt = 1.0 / 4000.0;
  o.length = 0.1;
  o.f_max = 1000.0;
  const MovingKernel K(model, v, o);
  const int n_steps = 2000;  // 0.5 s: 0.4 s of settling beyond the kernel length
  std::vector<double> F(n_steps);
  for (int k = 0; k < n_steps; ++k) F[k] = std::cos(W * k * o.dt);
  std::vector<double> xs;
  for (int k = n_steps - 100; k < n_steps; ++k) xs.push_back(v * k * o.dt);
  const MovingResult exact = model.moving(v, f, xs, 0);  // closed-form envelopes at the contact
  const struct {
    KernelOutput o;
    const Eigen::VectorXcd& E;
    const char* name;
  } outputs[] = {{KernelOutput::RailDisplacement, exact.rail, "rail"},
                 {KernelOutput::PadForce, exact.pad, "pad"},
                 {KernelOutput::SlabDisplacement, exact.slab_seat, "slab at the seat"}};
  for (const auto& out : outputs) {
    double worst = 0.0;
    const double scale = out.E.cwiseAbs().maxCoeff();
    for (int i = 0; i < 100; ++i) {
      const int k = n_steps - 100 + i;
      const std::vector<double> hist(F.rbegin() + (n_steps - 1 - k), F.rend());
      const double y = K.convolve(out.o, K.phase(xs[i]), hist.data(), k + 1);
      // The force is piecewise linear between samples (first-order hold): a sampled cosine is seen
      // as its linear interpolation, whose fundamental is sinc^2(W dt / 2) of the cosine.
      const double x = 0.5 * W * o.dt, hold = std::pow(std::sin(x) / x, 2);
      const double ref = hold * (out.E(i) * std::exp(kI * (W * k * o.dt))).real();
      // The seat outputs jump where the nearest fastener changes; skip the sample interval there.
      if (out.o != KernelOutput::RailDisplacement) {
        const auto ph = K.phase(xs[i]);
        if (K.seat(ph.j) != K.seat(ph.j1)) continue;
      }
      worst = std::max(worst, std::abs(y - ref));
    }
    std::printf("kernel %s: %d phases x %d lags, worst error %.2e of the envelope\n", out.name, K.phases(), K.lags(),
                worst / scale);
    EXPECT_LT(worst / scale, kKernelTol) << out.name;
  }
}

#include "track_unit.hpp"

// Several contacts: the kernel at an offset reproduces the core's envelope at that offset, and a
// unit with two contacts is the superposition of its pair kernels.
TEST(Kernel, OffsetKernelReproducesTheEnvelopeAtTheOffset) {
  const TrackModel model(kelvin_voigt_equivalent(TrackParams::default_track(), 500.0));
  const double v = 50.0, f = 213.0, W = 2 * kPi * f;
  KernelOptions o;
  o.dt = 1.0 / 4000.0;
  o.length = 0.1;
  o.f_max = 1000.0;
  const auto ks = MovingKernel::build(model, v, o, {0.0, 2.5, -2.5});
  const int n_steps = 2000;
  std::vector<double> F(n_steps);
  for (int k = 0; k < n_steps; ++k) F[k] = std::cos(W * k * o.dt);
  std::vector<double> xs;
  for (int k = n_steps - 100; k < n_steps; ++k) xs.push_back(v * k * o.dt);
  const auto exact = model.moving_offsets(v, f, xs, {0.0, 2.5, -2.5}, o.n_harmonics);
  for (int q = 0; q < 3; ++q) {
    const MovingKernel& K = *ks[q];
    EXPECT_EQ(K.offset(), (std::vector<double>{0.0, 2.5, -2.5})[q]);
    double worst = 0.0;
    const double scale = exact[q].rail.cwiseAbs().maxCoeff();
    for (int i = 0; i < 100; ++i) {
      const int k = n_steps - 100 + i;
      const std::vector<double> hist(F.rbegin() + (n_steps - 1 - k), F.rend());
      const double x = 0.5 * W * o.dt, hold = std::pow(std::sin(x) / x, 2);
      const double ref = hold * (exact[q].rail(i) * std::exp(kI * (W * k * o.dt))).real();
      worst = std::max(worst, std::abs(K.convolve(KernelOutput::RailDisplacement, K.phase(xs[i]), hist.data(), k + 1) - ref));
    }
    std::printf("offset kernel %+g m: worst error %.2e of the envelope\n", K.offset(), worst / scale);
    EXPECT_LT(worst / scale, kKernelTol) << "offset " << K.offset();
  }
}

TEST(TrackUnit, TwoContactsAreTheSuperpositionOfTheirPairKernels) {
  const TrackModel model(kelvin_voigt_equivalent(TrackParams::default_track(), 500.0));
  const double v = 83.33;
  KernelOptions o;
  o.dt = 2e-4;
  o.length = 0.02;
  o.phases = 20;
  o.n_harmonics = 20;
  ContactKernels ck;
  ck.wheel_offsets = {0.0, 2.5};
  const std::vector<double> offs = pair_offsets(ck.wheel_offsets, ck.pair);
  ASSERT_EQ(offs.size(), 3u);  // 0, -2.5 (receiver 0 <- source 1), +2.5
  ck.kernels = MovingKernel::build(model, v, o, offs);
  auto run = [&](double a1, double a2, std::vector<double>& y0, std::vector<double>& y1) {
    TrackUnit u(ck, v, 0.01);
    u.set_position(0.0);
    for (int k = 0; k < 300; ++k) {
      u.step(k * o.dt, o.dt);
      u.set_force(0, a1 * (7e4 + 1e4 * std::sin(0.37 * k)));
      u.set_force(1, a2 * (6e4 + 2e4 * std::cos(0.21 * k)));
      u.set_position(v * (k + 1) * o.dt);
      y0.push_back(u.output(KernelOutput::RailDisplacement, 0));
      y1.push_back(u.output(KernelOutput::PadForce, 1));
    }
  };
  std::vector<double> a0, a1, b0, b1, c0, c1;
  run(1.0, 1.0, a0, a1);
  run(1.0, 0.0, b0, b1);
  run(0.0, 1.0, c0, c1);
  // contact 0 alone, through its own (point) kernel, as a single-contact unit
  TrackUnit single(ck.kernels[ck.pair[0]], v, 0.01);
  single.set_position(0.0);
  double worst = 0.0, scale = 0.0, worst_pad = 0.0, scale_pad = 0.0;
  for (int k = 0; k < 300; ++k) {
    single.step(k * o.dt, o.dt);
    single.set_force(7e4 + 1e4 * std::sin(0.37 * k));
    single.set_position(v * (k + 1) * o.dt);
    EXPECT_EQ(single.output(KernelOutput::RailDisplacement), b0[k]);  // bit for bit: the cross term of a zero force is 0
    worst = std::max(worst, std::abs(a0[k] - b0[k] - c0[k]));
    scale = std::max(scale, std::abs(a0[k]));
    worst_pad = std::max(worst_pad, std::abs(a1[k] - b1[k] - c1[k]));
    scale_pad = std::max(scale_pad, std::abs(a1[k]));
  }
  // superposition up to the single-precision rounding of the cross pairs
  EXPECT_LT(worst / scale, 1e-6);
  EXPECT_LT(worst_pad / scale_pad, 1e-6);
  EXPECT_GT(std::abs(c0.back()), 1e-3 * scale);  // and the other contact's force does reach contact 0
  // the state round trip with two contacts
  TrackUnit u(ck, v, 0.01);
  u.set_position(0.0);
  for (int k = 0; k < 50; ++k) {
    u.step(k * o.dt, o.dt);
    u.set_force(0, 1e4 * k);
    u.set_force(1, -5e3 * k);
    u.set_position(v * (k + 1) * o.dt);
  }
  const auto state = u.serialize();
  const double y_before = u.output(KernelOutput::RailVelocity, 1);
  u.step(50 * o.dt, o.dt);
  u.restore(state);
  EXPECT_EQ(u.output(KernelOutput::RailVelocity, 1), y_before);
}

TEST(TrackUnit, ContactLayoutsAreChecked) {
  std::vector<int> pair;
  EXPECT_THROW(pair_offsets({0.0, 0.0005}, pair), ParameterError);   // closer than 1 mm
  EXPECT_THROW(pair_offsets({1.0, 2.0}, pair), ParameterError);      // the first is not the origin
  EXPECT_THROW(pair_offsets({0.0, NAN}, pair), ParameterError);
  EXPECT_THROW(pair_offsets({}, pair), ParameterError);
  const auto offs = pair_offsets({0.0, 2.5, 20.0, 22.5}, pair);
  EXPECT_EQ(offs.size(), 9u);  // 0, +-2.5, +-17.5, +-20, +-22.5 less the repeats: 2.5 twice
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) {
      const double w[] = {0.0, 2.5, 20.0, 22.5};
      EXPECT_NEAR(offs[pair[i * 4 + j]], i == j ? 0.0 : w[i] - w[j], 1e-12);
    }
}
