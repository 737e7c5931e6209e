#include "support.hpp"

#include <cmath>

namespace slabtrack {

CellPoint locate(double x, double L) {
  CellPoint p;
  const double j = std::floor(x / L);
  p.cell = static_cast<int>(j);
  p.s = x - j * L;
  if (p.s >= L) {
    p.s -= L;
    p.cell += 1;
  }
  if (p.s < 0.0) p.s = 0.0;
  return p;
}

// ------------------------------------------------------------------ free-free slab
FreeFreeSlab::FreeFreeSlab(const Beam& beam, double length, cd foundation, double w)
    : waves_(beam.waves(w, foundation)), Ls_(length) {
  for (int r = 0; r < 2; ++r) {
    const cd iq = kI * waves_.q[r];
    iq2_[r] = iq * iq;
    iq3_[r] = iq2_[r] * iq;
  }
  // Rows: w''(0), w'''(0), w''(Ls), w'''(Ls). Columns: C1, C2, D1, D2.
  // d^n/dy^n exp(-i q y) = (-iq)^n exp(-i q y); d^n/dy^n exp(-i q (Ls - y)) = (iq)^n exp(-i q (Ls - y)).
  Eigen::Matrix4cd M;
  for (int r = 0; r < 2; ++r) {
    const cd aL = std::exp(-kI * waves_.q[r] * Ls_);
    const cd m2 = iq2_[r], m3 = -iq3_[r], p2 = iq2_[r], p3 = iq3_[r];
    M(0, r) = m2;
    M(1, r) = m3;
    M(2, r) = m2 * aL;
    M(3, r) = m3 * aL;
    M(0, 2 + r) = p2 * aL;
    M(1, 2 + r) = p3 * aL;
    M(2, 2 + r) = p2;
    M(3, 2 + r) = p3;
  }
  lu_.compute(M);
}

FreeFreeSlab::Point FreeFreeSlab::point(double y) const {
  Point p;
  p.y = y;
  for (int r = 0; r < 2; ++r) {
    p.E[r] = std::exp(-kI * waves_.q[r] * y);
    p.F[r] = std::exp(-kI * waves_.q[r] * (Ls_ - y));
    p.Einv[r] = std::exp(kI * waves_.q[r] * y);
    p.Finv[r] = std::exp(kI * waves_.q[r] * (Ls_ - y));
  }
  return p;
}

Eigen::Vector4cd FreeFreeSlab::coefficients(const Point& load) const {
  // The load's own field A exp(-i q |y - y0|) at the ends: at y = 0 (side y < y0, derivatives
  // (iq)^n) its value is A E(y0); at y = Ls (side y > y0, derivatives (-iq)^n) it is A F(y0).
  Eigen::Vector4cd rhs = Eigen::Vector4cd::Zero();
  for (int r = 0; r < 2; ++r) {
    const cd e0 = waves_.A[r] * load.E[r], e1 = waves_.A[r] * load.F[r];
    rhs(0) -= iq2_[r] * e0;
    rhs(1) -= iq3_[r] * e0;
    rhs(2) -= iq2_[r] * e1;
    rhs(3) += iq3_[r] * e1;
  }
  return lu_.solve(rhs);
}

cd FreeFreeSlab::displacement(const Point& at, const Point& load, const Eigen::Vector4cd& c) const {
  cd u = 0.0;
  const bool after = at.y >= load.y;
  for (int r = 0; r < 2; ++r) {
    // exp(-i q |y - y0|) as a ratio of two factors that decay towards it (magnitude <= 1), unless
    // their inverses (fast_inv of |E|^2) may underflow: then directly, as in LatticeSum.
    const cd g = std::abs(waves_.q[r].imag()) * Ls_ > LatticeSum::kFactorLimit
                     ? std::exp(-kI * waves_.q[r] * std::abs(at.y - load.y))
                 : after ? at.E[r] * load.Einv[r] : at.F[r] * load.Finv[r];
    u += waves_.A[r] * g + c(r) * at.E[r] + c(2 + r) * at.F[r];
  }
  return u;
}

namespace {

// int_0^l exp(-i z y) dy = (1 - exp(-i z l)) / (i z), with its series near z l = 0.
cd exp_integral(cd z, double l) {
  const cd u = -kI * z * l;
  if (std::abs(u) < 1e-4) return l * (1.0 + u / 2.0 + u * u / 6.0);
  return (std::exp(u) - 1.0) / (-kI * z);
}

// ------------------------------------------------------------------ separate slabs
class SeparateSlabs final : public Support {
 public:
  SeparateSlabs(const TrackParams& p)
      : beam_(slab_section(p.slab)), layer_(p.layer), Ls_(p.slab.length), L_(p.cell_length),
        a_(p.fastener.positions) {}

  class AtW final : public SupportAtFrequency {
   public:
    AtW(const SeparateSlabs& s, double w)
        : s_(s), slab_(s.beam_, s.Ls_, spring_stiffness(s.layer_.stiffness_per_length, s.layer_.loss_factor, s.layer_.dashpot_per_length, w), w) {
      const int N = static_cast<int>(s.a_.size());
      pts_.resize(N);
      coef_.resize(N);
      H_.resize(N, N);
      for (int l = 0; l < N; ++l) {
        pts_[l] = slab_.point(s.a_[l]);
        coef_[l] = slab_.coefficients(pts_[l]);
      }
      for (int k = 0; k < N; ++k)
        for (int l = 0; l <= k; ++l) H_(k, l) = H_(l, k) = slab_.displacement(pts_[k], pts_[l], coef_[l]);  // reciprocity
    }
    void fastener_matrix(double, Eigen::MatrixXcd& H) const override { H = H_; }
    void response_row(double b, double x, Eigen::Ref<Eigen::RowVectorXcd> row) const override {
      // Slab coordinate under x; in a joint gap, the nearer slab end.
      CellPoint c = locate(x, s_.L_);
      if (c.s > s_.Ls_) {
        // Ties (mid-gap, up to rounding of x - j L) go to the slab behind, whatever the cell index.
        const double tie = 1e-9 * s_.L_;
        if (c.s - s_.Ls_ <= s_.L_ - c.s + tie) {
          c.s = s_.Ls_;
        } else {
          c.s = 0.0;
          c.cell += 1;
        }
      }
      const cd phase = c.cell == 0 ? cd(1.0) : std::exp(kI * (b * s_.L_ * c.cell));
      const FreeFreeSlab::Point at = slab_.point(c.s);
      for (int l = 0; l < row.size(); ++l) row(l) = phase * slab_.displacement(at, pts_[l], coef_[l]);
    }
    bool local_in_cells() const override { return true; }
    void harmonics(double b, const Eigen::VectorXcd& R, Eigen::Ref<Eigen::VectorXcd> out) const override {
      // The slab of cell 0 carries w(y) = sum_l R_l [sum_r A_r exp(-i q_r |y - a_l|) + C_rl exp(-i q_r y)
      // + D_rl exp(-i q_r (Ls - y))] on [0, Ls]; nothing in the gap. Integrals of exponentials, each
      // written with factors of magnitude <= 1.
      const int H = static_cast<int>(out.size() - 1) / 2;
      const Waves& wv = slab_.waves();
      const double Ls = s_.Ls_, L = s_.L_;
      for (int n = -H; n <= H; ++n) {
        const double k = b + 2.0 * kPi * n / L;
        cd sum = 0.0;
        for (int r = 0; r < 2; ++r) {
          const cd q = wv.q[r];
          const cd aL = std::exp(-kI * q * Ls), eL = std::exp(-kI * k * Ls);
          const cd IC = exp_integral(q + k, Ls);                         // int exp(-i q y) exp(-i k y)
          const cd ID = (q - k == cd(0.0)) ? Ls * eL : (eL - aL) / (kI * (q - k));  // int exp(-iq(Ls-y)) exp(-iky)
          for (int l = 0; l < static_cast<int>(R.size()); ++l) {
            const double al = s_.a_[l];
            const cd ea = std::exp(-kI * k * al);
            // int_0^al exp(-i q (al - y)) exp(-i k y) dy = exp(-i k al) int_0^al exp(-i (q - k) u) du
            const cd left = ea * exp_integral(q - k, al);
            // int_al^Ls exp(-i q (y - al)) exp(-i k y) dy = exp(-i k al) int_0^(Ls-al) exp(-i (q + k) u) du
            const cd right = ea * exp_integral(q + k, Ls - al);
            sum += R(l) * (wv.A[r] * (left + right) + coef_[l](r) * IC + coef_[l](2 + r) * ID);
          }
        }
        out(n + H) = sum / L;
      }
    }

   private:
    const SeparateSlabs& s_;
    FreeFreeSlab slab_;
    std::vector<FreeFreeSlab::Point> pts_;
    std::vector<Eigen::Vector4cd> coef_;
    Eigen::MatrixXcd H_;
  };

  std::unique_ptr<SupportAtFrequency> at(double w) const override { return std::make_unique<AtW>(*this, w); }
  double smeared_mass() const override { return beam_.section().rhoA * Ls_ / L_; }
  double smeared_stiffness() const override { return layer_.stiffness_per_length * Ls_ / L_; }
  double smeared_bending() const override { return beam_.section().EI * Ls_ / L_; }

 private:
  Beam beam_;
  LayerParams layer_;
  double Ls_, L_;
  std::vector<double> a_;
};

// ------------------------------------------------------------------ continuous slab
class ContinuousSlab final : public Support {
 public:
  ContinuousSlab(const TrackParams& p) : beam_(slab_section(p.slab)), layer_(p.layer), L_(p.cell_length), a_(p.fastener.positions) {}

  class AtW final : public SupportAtFrequency {
   public:
    AtW(const ContinuousSlab& s, double w)
        : s_(s), waves_(s.beam_.waves(w, spring_stiffness(s.layer_.stiffness_per_length, s.layer_.loss_factor, s.layer_.dashpot_per_length, w))),
          w_(w), ks_(spring_stiffness(s.layer_.stiffness_per_length, s.layer_.loss_factor, s.layer_.dashpot_per_length, w)) {}
    void fastener_matrix(double b, Eigen::MatrixXcd& H) const override {
      const LatticeSum G(waves_, b, s_.L_);
      const int N = static_cast<int>(s_.a_.size());
      H.resize(N, N);
      for (int k = 0; k < N; ++k)
        for (int l = 0; l < N; ++l) H(k, l) = G(s_.a_[k] - s_.a_[l]);
    }
    void response_row(double b, double x, Eigen::Ref<Eigen::RowVectorXcd> row) const override {
      const LatticeSum G(waves_, b, s_.L_);
      for (int l = 0; l < row.size(); ++l) row(l) = G(x - s_.a_[l]);
    }
    bool local_in_cells() const override { return false; }
    void harmonics(double b, const Eigen::VectorXcd& R, Eigen::Ref<Eigen::VectorXcd> out) const override {
      // w(x) = sum_l R_l G_s(x - a_l) and G_s = (1/L) sum_n exp(i k_n xi) / D_s(k_n):
      // W_n = (1/L) sum_l R_l exp(-i k_n a_l) / D_s(k_n, w).
      const int H = static_cast<int>(out.size() - 1) / 2;
      for (int n = -H; n <= H; ++n) {
        const double k = b + 2.0 * kPi * n / s_.L_;
        cd sum = 0.0;
        for (int l = 0; l < static_cast<int>(R.size()); ++l) sum += R(l) * std::exp(-kI * (k * s_.a_[l]));
        out(n + H) = sum / (s_.L_ * s_.beam_.dynamic_stiffness(k, w_, ks_));
      }
    }

   private:
    const ContinuousSlab& s_;
    Waves waves_;
    double w_ = 0.0;
    cd ks_ = 0.0;
  };

  std::unique_ptr<SupportAtFrequency> at(double w) const override { return std::make_unique<AtW>(*this, w); }
  double smeared_mass() const override { return beam_.section().rhoA; }
  double smeared_stiffness() const override { return layer_.stiffness_per_length; }
  double smeared_bending() const override { return beam_.section().EI; }

 private:
  Beam beam_;
  LayerParams layer_;
  double L_;
  std::vector<double> a_;
};

// ------------------------------------------------------------------ sleepers
class Sleepers final : public Support {
 public:
  Sleepers(const TrackParams& p) : sl_(p.sleeper), L_(p.cell_length), a_(p.fastener.positions) {}

  class AtW final : public SupportAtFrequency {
   public:
    AtW(const Sleepers& s, double w) : s_(s) {
      h_ = 1.0 / (spring_stiffness(s.sl_.ballast_stiffness, s.sl_.ballast_loss_factor, s.sl_.ballast_dashpot, w) - s.sl_.mass * w * w);
    }
    void fastener_matrix(double, Eigen::MatrixXcd& H) const override {
      const int N = static_cast<int>(s_.a_.size());
      H = Eigen::MatrixXcd::Identity(N, N) * h_;
    }
    void response_row(double b, double x, Eigen::Ref<Eigen::RowVectorXcd> row) const override {
      // The nearest sleeper (its fastener may belong to a neighbouring cell).
      const CellPoint c = locate(x, s_.L_);
      int best_l = 0, best_j = 0;
      double best = std::numeric_limits<double>::infinity();
      for (int j = -1; j <= 1; ++j)
        for (std::size_t l = 0; l < s_.a_.size(); ++l) {
          const double d = std::abs(c.s - (s_.a_[l] + j * s_.L_));
          if (d < best) {
            best = d;
            best_l = static_cast<int>(l);
            best_j = j;
          }
        }
      row.setZero();
      row(best_l) = h_ * std::exp(kI * (b * s_.L_ * (c.cell + best_j)));
    }
    bool local_in_cells() const override { return true; }
    void harmonics(double b, const Eigen::VectorXcd& R, Eigen::Ref<Eigen::VectorXcd> out) const override {
      const int H = static_cast<int>(out.size() - 1) / 2;
      for (int n = -H; n <= H; ++n) {
        const double k = b + 2.0 * kPi * n / s_.L_;
        cd sum = 0.0;
        for (int l = 0; l < static_cast<int>(R.size()); ++l) sum += h_ * R(l) * std::exp(-kI * (k * s_.a_[l]));
        out(n + H) = sum / s_.L_;
      }
    }

   private:
    const Sleepers& s_;
    cd h_;
  };

  std::unique_ptr<SupportAtFrequency> at(double w) const override { return std::make_unique<AtW>(*this, w); }
  double smeared_mass() const override { return sl_.mass * a_.size() / L_; }
  double smeared_stiffness() const override { return sl_.ballast_stiffness * a_.size() / L_; }
  double smeared_bending() const override { return 0.0; }

 private:
  SleeperParams sl_;
  double L_;
  std::vector<double> a_;
};

}  // namespace

std::unique_ptr<Support> make_support(const TrackParams& p) {
  switch (p.support) {
    case SupportType::SeparateSlabs: return std::make_unique<SeparateSlabs>(p);
    case SupportType::ContinuousSlab: return std::make_unique<ContinuousSlab>(p);
    case SupportType::Sleepers: return std::make_unique<Sleepers>(p);
  }
  throw ParameterError("support.type", "one of separate_slabs, continuous_slab, sleepers");
}

}  // namespace slabtrack
