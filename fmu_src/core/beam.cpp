#include "beam.hpp"

#include <cmath>
#include <limits>

namespace slabtrack {

Beam::Beam(const BeamSection& section) : section_(section) {}

cd Beam::dynamic_stiffness(cd b, double w, cd s) const {
  const double w2 = w * w;
  const cd ei = EI(w);
  if (!section_.shear) return ei * b * b * b * b - section_.rhoA * w2 + s;
  const cd kga = kGA(w);
  const cd kb = kga * b;
  return kga * b * b - section_.rhoA * w2 + s - kb * kb / (ei * b * b + kga - section_.rhoI * w2);
}

cd Beam::inverse_dynamic_stiffness(double b, double w, cd s) const {
  const double w2 = w * w;
  const cd ei = EI(w);
  if (!section_.shear) return fast_inv(ei * (b * b * b * b) - section_.rhoA * w2 + s);
  // 1/D = N/P with N = EI b^2 + kGA - rhoI w^2, P = (kGA b^2 - rhoA w^2 + s) N - (kGA b)^2: one division.
  const cd kga = kGA(w);
  const cd n = ei * (b * b) + kga - section_.rhoI * w2;
  const cd kb = kga * b;
  return fast_div(n, (kga * (b * b) - section_.rhoA * w2 + s) * n - kb * kb);
}

cd Beam::rotation_ratio(cd k, double w) const {
  if (!section_.shear) return -kI * k;
  const cd kga = kGA(w);
  return -kI * k * kga / (EI(w) * k * k + kga - section_.rhoI * w * w);
}

namespace {

// Square root with Im < 0; for a (numerically) real root, the sign that makes the wave outgoing:
// exp(i(w t - q x)) travels in +x for w > 0, so Re q has the sign of w (limiting absorption).
cd decaying_root(cd r, double w) {
  cd q = std::sqrt(r);
  const double tiny = 1e-14 * std::abs(q);
  if (std::abs(q.imag()) <= tiny) {
    if (q.real() * (w >= 0.0 ? 1.0 : -1.0) < 0.0) q = -q;
    q = cd(q.real(), -std::abs(q.imag()));
  } else if (q.imag() > 0.0) {
    q = -q;
  }
  return q;
}

}  // namespace

Waves Beam::waves(double w, cd s) const {
  // The denominator of 1/D as a polynomial in r = b^2: P(r) = a r^2 + bb r + c, with
  // 1/D = Nn(r)/P(r). The residues of exp(i b x) N/P at b = -q_r give the amplitudes A_r.
  const double w2 = w * w;
  const cd ei = EI(w);
  cd a, bb, c, n1, n0;
  if (section_.shear) {
    const cd kga = kGA(w);
    a = ei * kga;
    bb = -kga * section_.rhoI * w2 + ei * (s - section_.rhoA * w2);
    c = (s - section_.rhoA * w2) * (kga - section_.rhoI * w2);
    n1 = ei;
    n0 = kga - section_.rhoI * w2;
  } else {
    a = ei;
    bb = 0.0;
    c = s - section_.rhoA * w2;
    n1 = 0.0;
    n0 = 1.0;
  }
  if (c == cd(0.0)) throw NumericalError("beam Green's function requested at w = 0 without foundation");
  // Stable quadratic roots.
  const cd disc = std::sqrt(bb * bb - 4.0 * a * c);
  const cd t = (std::real(std::conj(bb) * disc) >= 0.0) ? -0.5 * (bb + disc) : -0.5 * (bb - disc);
  const cd r1 = t / a;
  const cd r2 = c / t;
  Waves out;
  out.q[0] = decaying_root(r1, w);
  out.q[1] = decaying_root(r2, w);
  const cd dr = r1 - r2;
  out.A[0] = (n1 * r1 + n0) / (2.0 * kI * out.q[0] * a * dr);
  out.A[1] = -(n1 * r2 + n0) / (2.0 * kI * out.q[1] * a * dr);
  return out;
}

cd green(const Waves& waves, double x) {
  const double ax = std::abs(x);
  return waves.A[0] * std::exp(-kI * waves.q[0] * ax) + waves.A[1] * std::exp(-kI * waves.q[1] * ax);
}

LatticeSum::LatticeSum(const Waves& waves, double b, double L)
    : waves_(waves), L_(L), z_(std::exp(kI * (b * L))) {
  // For 0 <= xi < L:
  //   sum_{j<=0} g(xi - jL) z^j = A exp(-i q xi) / (1 - a/z),          a = exp(-i q L)
  //   sum_{j>=1} g(xi - jL) z^j = A exp(-i q (L - xi)) z / (1 - a z).
  for (int r = 0; r < 2; ++r) {
    const cd a = std::exp(-kI * waves.q[r] * L);
    aL_[r] = a;
    c_left_[r] = waves.A[r] / (1.0 - a / z_);
    c_right_[r] = waves.A[r] * z_ / (1.0 - a * z_);
    direct_[r] = std::abs(waves.q[r].imag()) * L > kFactorLimit;
  }
  zinv_ = std::conj(z_);  // |z| = 1 for real b
}

cd LatticeSum::reduced(double xi0) const {
  cd sum = 0.0;
  for (int r = 0; r < 2; ++r) {
    sum += c_left_[r] * std::exp(-kI * waves_.q[r] * xi0) + c_right_[r] * std::exp(-kI * waves_.q[r] * (L_ - xi0));
  }
  return sum;
}

cd LatticeSum::operator()(double xi) const {
  const double m = std::floor(xi / L_);
  double xi0 = xi - m * L_;
  double mm = m;
  if (xi0 >= L_) {  // rounding
    xi0 -= L_;
    mm += 1.0;
  }
  if (xi0 < 0.0) xi0 = 0.0;
  const cd g0 = reduced(xi0);
  if (mm == 0.0) return g0;
  return g0 * std::pow(z_, static_cast<int>(mm));
}

cd lattice_sum_spectral(const Beam& beam, double w, cd s, double xi, double b, double L, long n_max) {
  // Sum pairs (n, -n) from the largest |n| downward to limit rounding.
  cd sum = 0.0;
  for (long n = n_max; n >= 1; --n) {
    for (long sn : {n, -n}) {
      const double kn = b + 2.0 * kPi * static_cast<double>(sn) / L;
      sum += std::exp(kI * (kn * xi)) / beam.dynamic_stiffness(kn, w, s);
    }
  }
  sum += std::exp(kI * (b * xi)) / beam.dynamic_stiffness(b, w, s);
  return sum / L;
}

}  // namespace slabtrack
