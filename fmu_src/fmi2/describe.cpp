// The <ModelVariables> and <ModelStructure> of modelDescription.xml from the variable table, so
// that the XML and the binary cannot drift apart.
#include <cmath>
#include <cstdio>
#include <sstream>
#include <string>

#include "variables.hpp"

namespace slabtrack::fmu {

namespace {

std::string xml_escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    switch (c) {
      case '&': o += "&amp;"; break;
      case '<': o += "&lt;"; break;
      case '>': o += "&gt;"; break;
      case '"': o += "&quot;"; break;
      default: o += c;
    }
  }
  return o;
}

std::string number(double x) {
  char b[64];
  std::snprintf(b, sizeof b, "%.17g", x);
  return b;
}

const char* causality(Causality c) {
  switch (c) {
    case Causality::Parameter: return "parameter";
    case Causality::CalculatedParameter: return "calculatedParameter";
    case Causality::Input: return "input";
    case Causality::Output: return "output";
  }
  return "";
}

const char* variability(Variability v) {
  switch (v) {
    case Variability::Fixed: return "fixed";
    case Variability::Tunable: return "tunable";
    case Variability::Continuous: return "continuous";
  }
  return "";
}

bool has_start(const Variable& v) { return v.causality == Causality::Parameter || v.causality == Causality::Input; }

std::string scalar_variable(const Variable& v) {
  std::ostringstream s;
  s << "    <ScalarVariable name=\"" << v.name << "\" valueReference=\"" << v.vr << "\" causality=\"" << causality(v.causality)
    << "\" variability=\"" << variability(v.variability) << "\"";
  if (v.causality == Causality::CalculatedParameter) s << " initial=\"calculated\"";
  s << " description=\"" << xml_escape(v.description) << "\">\n      ";
  auto range = [&](bool integer) {
    std::string r;
    if (std::isfinite(v.min)) r += " min=\"" + (integer ? std::to_string(static_cast<long>(v.min)) : number(v.min)) + "\"";
    if (std::isfinite(v.max)) r += " max=\"" + (integer ? std::to_string(static_cast<long>(v.max)) : number(v.max)) + "\"";
    return r;
  };
  switch (v.type) {
    case Type::Real:
      s << "<Real";
      if (*v.unit) s << " unit=\"" << v.unit << "\"";
      s << range(false);
      if (has_start(v)) s << " start=\"" << number(v.start) << "\"";
      s << "/>";
      break;
    case Type::Integer:
      s << "<Integer" << range(true);
      if (has_start(v)) s << " start=\"" << static_cast<long>(v.start) << "\"";
      s << "/>";
      break;
    case Type::Enumeration:
      s << "<Enumeration declaredType=\"" << v.declared << "\"" << range(true);
      if (has_start(v)) s << " start=\"" << static_cast<long>(v.start) << "\"";
      s << "/>";
      break;
    case Type::Boolean:
      s << "<Boolean";
      if (has_start(v)) s << " start=\"" << (v.start != 0.0 ? "true" : "false") << "\"";
      s << "/>";
      break;
  }
  s << "\n    </ScalarVariable>";
  return s.str();
}

}  // namespace

std::string model_variables_xml(int wheels) {
  const auto& vars = variable_table(wheels).vars;
  std::ostringstream mv;
  mv << "  <ModelVariables>\n";
  for (std::size_t i = 0; i < vars.size(); ++i) mv << "    <!-- index " << i + 1 << " -->\n" << scalar_variable(vars[i]) << "\n";
  mv << "  </ModelVariables>";
  return mv.str();
}

std::string model_structure_xml(int wheels) {
  const VariableTable& t = variable_table(wheels);
  const auto& vars = t.vars;
  // Every output under a contact feeds through the forces of all contacts (the track couples
  // them) and the position.
  std::string deps, kinds;
  for (int j = 0; j < t.wheels; ++j) {
    deps += std::to_string(t.find(contact_vr(ContactVar::Force, j), Type::Real) + 1) + " ";
    kinds += "dependent ";
  }
  const int i_pos = t.find(vr::contact_position, Type::Real) + 1;
  deps += std::to_string(i_pos);
  kinds += "dependent";
  std::ostringstream ms;
  ms << "  <ModelStructure>\n    <Outputs>\n";
  for (std::size_t i = 0; i < vars.size(); ++i) {
    if (vars[i].causality != Causality::Output) continue;
    if (vars[i].vr == vr::phase)
      ms << "      <Unknown index=\"" << i + 1 << "\" dependencies=\"" << i_pos << "\" dependenciesKind=\"dependent\"/>\n";
    else
      ms << "      <Unknown index=\"" << i + 1 << "\" dependencies=\"" << deps << "\" dependenciesKind=\"" << kinds << "\"/>\n";
  }
  ms << "    </Outputs>\n    <InitialUnknowns>\n";
  for (std::size_t i = 0; i < vars.size(); ++i)
    if (vars[i].causality == Causality::Output || vars[i].causality == Causality::CalculatedParameter)
      ms << "      <Unknown index=\"" << i + 1 << "\"/>\n";
  ms << "    </InitialUnknowns>\n  </ModelStructure>";
  return ms.str();
}

}  // namespace slabtrack::fmu
