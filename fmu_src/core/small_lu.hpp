// Dense LU with partial pivoting for the small complex Floquet systems (N = fasteners per cell).
// Pivots are chosen by |Re| + |Im| instead of the modulus: the choice is as stable for partial
// pivoting and avoids a hypot() per candidate, which dominated Eigen's complex LU here.
#pragma once
#include <Eigen/Dense>
#include <cmath>
#include <vector>

#include "types.hpp"

namespace slabtrack {

class SmallLU {
 public:
  void compute(const Eigen::MatrixXcd& A) {
    lu_ = A;
    const Eigen::Index n = lu_.rows();
    perm_.resize(n);
    for (Eigen::Index i = 0; i < n; ++i) perm_[i] = i;
    for (Eigen::Index k = 0; k < n; ++k) {
      Eigen::Index p = k;
      double best = -1.0;
      for (Eigen::Index i = k; i < n; ++i) {
        const double m = std::abs(lu_(i, k).real()) + std::abs(lu_(i, k).imag());
        if (m > best) {
          best = m;
          p = i;
        }
      }
      if (best == 0.0) throw NumericalError("singular Floquet system");
      if (p != k) {
        lu_.row(k).swap(lu_.row(p));
        std::swap(perm_[k], perm_[p]);
      }
      const cd inv = 1.0 / lu_(k, k);
      for (Eigen::Index i = k + 1; i < n; ++i) {
        const cd l = lu_(i, k) * inv;
        lu_(i, k) = l;
        for (Eigen::Index j = k + 1; j < n; ++j) lu_(i, j) -= l * lu_(k, j);
      }
    }
  }
  Eigen::VectorXcd solve(const Eigen::VectorXcd& b) const {
    const Eigen::Index n = lu_.rows();
    Eigen::VectorXcd x(n);
    for (Eigen::Index i = 0; i < n; ++i) x(i) = b(perm_[i]);
    for (Eigen::Index i = 0; i < n; ++i)
      for (Eigen::Index j = 0; j < i; ++j) x(i) -= lu_(i, j) * x(j);
    for (Eigen::Index i = n - 1; i >= 0; --i) {
      for (Eigen::Index j = i + 1; j < n; ++j) x(i) -= lu_(i, j) * x(j);
      x(i) /= lu_(i, i);
    }
    return x;
  }

 private:
  Eigen::MatrixXcd lu_;
  std::vector<Eigen::Index> perm_;
};

}  // namespace slabtrack
