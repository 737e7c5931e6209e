#include "types.hpp"

#include <sstream>

namespace slabtrack {

namespace {
std::string format_error(const std::string& field, const std::string& expected, double got) {
  std::ostringstream s;
  s.precision(17);
  s << field << ": expected " << expected << ", got " << got;
  return s.str();
}
}  // namespace

ParameterError::ParameterError(const std::string& field, const std::string& expected, double got)
    : std::invalid_argument(format_error(field, expected, got)), field_(field) {}

ParameterError::ParameterError(const std::string& field, const std::string& message)
    : std::invalid_argument(field + ": " + message), field_(field) {}

}  // namespace slabtrack
