// Basic types, constants and the typed error of the slab-track core.
// C++17 + Eigen only: no FMI, no Python, no I/O, no globals.
#pragma once
#include <complex>
#include <stdexcept>
#include <string>

namespace slabtrack {

using cd = std::complex<double>;
constexpr double kPi = 3.14159265358979323846;
constexpr cd kI{0.0, 1.0};

/// Raised for a parameter or argument outside its allowed range. field() is the dotted name of
/// the parameter as it appears in the track file (e.g. "fastener.stiffness") or the argument name.
class ParameterError : public std::invalid_argument {
 public:
  ParameterError(const std::string& field, const std::string& expected, double got);
  ParameterError(const std::string& field, const std::string& message);
  const std::string& field() const noexcept { return field_; }

 private:
  std::string field_;
};

/// Raised when a numerical procedure fails (singular system, no convergence).
class NumericalError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// 1/b and a/b without the C99 inf/NaN recovery of std::complex division (about 5x faster). For
/// well-scaled values only: |b| between 1e-150 and 1e150 (all callers stay far inside that range).
inline cd fast_inv(cd b) {
  const double n = b.real() * b.real() + b.imag() * b.imag();
  return {b.real() / n, -b.imag() / n};
}
inline cd fast_div(cd a, cd b) { return a * fast_inv(b); }

/// sign of the angular frequency, with sgn(0) = 0.
inline double sgn(double w) { return static_cast<double>((w > 0.0) - (w < 0.0)); }

/// Complex dynamic stiffness of a spring with hysteretic loss factor and a viscous dashpot:
/// k (1 + i eta sgn(w)) + i w c, for the time convention exp(+i w t).
/// k [N/m or N/m^2], eta [-], c [N s/m or N s/m^2], w [rad/s].
inline cd spring_stiffness(double k, double eta, double c, double w) {
  return {k, k * eta * sgn(w) + w * c};
}

/// Complex modulus factor (1 + i eta sgn(w)) of a hysteretic material.
inline cd hysteretic(double eta, double w) { return {1.0, eta * sgn(w)}; }

}  // namespace slabtrack
