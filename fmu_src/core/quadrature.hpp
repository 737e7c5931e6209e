// Gauss-Legendre nodes and weights on (0, 1).
#pragma once
#include <vector>

namespace slabtrack {

struct GaussRule {
  std::vector<double> x;  ///< nodes in (0, 1)
  std::vector<double> w;  ///< weights, sum = 1
};

/// n-point Gauss-Legendre rule on (0, 1), by Newton iteration on the Legendre polynomial.
GaussRule gauss_legendre(int n);

}  // namespace slabtrack
