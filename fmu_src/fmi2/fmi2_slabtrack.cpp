// The FMI 2.0 Co-Simulation interface of the slab track: the only place where FMI meets the core.
// Every function checks the instance, the call order (a mask of allowed states) and its arguments,
// translates the core's exceptions into fmi2Error with a logged message that says what was
// expected and what arrived, and never lets an exception cross the C boundary.
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <memory>
#include <new>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <sys/stat.h>

#include "fmi2Functions.h"
#include "kernel_cache.hpp"
#include "track_unit.hpp"
#include "variables.hpp"

namespace st = slabtrack;
namespace fmu = slabtrack::fmu;

namespace {

// ------------------------------------------------------------------ states
enum State : unsigned {
  kInstantiated = 1u << 0,
  kInitialization = 1u << 1,
  kStepComplete = 1u << 2,
  kTerminated = 1u << 3,
  kError = 1u << 4,
};
constexpr unsigned kAnyState = kInstantiated | kInitialization | kStepComplete | kTerminated | kError;

const char* state_name(unsigned s) {
  switch (s) {
    case kInstantiated: return "instantiated";
    case kInitialization: return "initialization mode";
    case kStepComplete: return "step complete (slave initialized)";
    case kTerminated: return "terminated";
    case kError: return "error";
  }
  return "unknown";
}

std::string state_list(unsigned mask) {
  std::string s;
  for (unsigned b : {kInstantiated, kInitialization, kStepComplete, kTerminated, kError})
    if (mask & b) s += (s.empty() ? "" : ", ") + std::string(state_name(b));
  return s;
}

// The categories of modelDescription.xml.
const char* const kCategories[] = {"logStatusError", "logStatusWarning", "logFmiCall", "logKernel"};

// The message as the logger's format string with '%' doubled: importers that format it (C) print it
// as is, and importers that cannot read C varargs (ctypes-based, like fmpy) still get the text.
std::string as_format(const std::string& msg) {
  std::string o;
  for (char ch : msg) {
    o += ch;
    if (ch == '%') o += '%';
  }
  return o;
}

std::string fmt(const char* f, ...) {
  char buf[2048];
  va_list ap;
  va_start(ap, f);
  std::vsnprintf(buf, sizeof buf, f, ap);
  va_end(ap);
  return buf;
}

// ------------------------------------------------------------------ the instance
struct Instance {
  std::string name;
  fmi2CallbackFunctions cb{};
  bool logging_on = false;
  std::set<std::string> enabled;  // categories enabled by fmi2SetDebugLogging
  unsigned state = kInstantiated;
  std::string resources;  // resource directory ("" if none)
  const fmu::VariableTable* table = &fmu::variable_table(1);  // this FMU's variables (by its GUID)

  std::vector<double> start;   // start values (the table's, overridden by resources/start_values.txt)
  std::vector<double> values;  // current values of all variables
  double t_start = 0.0;

  std::vector<std::shared_ptr<const st::MovingKernel>> kernels;  // per distinct contact offset
  std::string kernel_key;
  std::unique_ptr<st::TrackUnit> unit;

  void log(fmi2Status status, const char* category, const std::string& msg) const {
    if (!cb.logger) return;
    const bool error = status == fmi2Error || status == fmi2Fatal;
    if (!error && !(logging_on && (enabled.empty() || enabled.count(category)))) return;
    cb.logger(cb.componentEnvironment, name.c_str(), status, category, as_format(msg).c_str());
  }
  fmi2Status error(const std::string& msg) {
    log(fmi2Error, "logStatusError", msg);
    state = kError;
    return fmi2Error;
  }
  // Refused input or call that leaves the instance as it was (still an fmi2Error: by the
  // standard the simulation does not go on, except through fmi2SetFMUstate or fmi2Reset).
  fmi2Status refuse(const std::string& msg) { return error(msg); }
};

double get_value(const Instance& in, std::uint32_t vr, fmu::Type t) { return in.values[in.table->find(vr, t)]; }

double param(const Instance& in, const char* name) { return in.values[in.table->find(name)]; }

int wheels(const Instance& in) { return in.table->wheels; }

bool check(Instance* in, const char* fn, unsigned allowed) {
  if (!(in->state & allowed)) {
    in->error(fmt("%s: not allowed in state \"%s\" (allowed in: %s)", fn, state_name(in->state), state_list(allowed).c_str()));
    return false;
  }
  in->log(fmi2OK, "logFmiCall", fn);
  return true;
}

// ------------------------------------------------------------------ parameters -> core
st::TrackInputs track_inputs(const Instance& in) {
  st::TrackInputs t;
  st::TrackParams& p = t.track;
  p.rail.E = param(in, "rail.E");
  p.rail.G = param(in, "rail.G");
  p.rail.rho = param(in, "rail.rho");
  p.rail.A = param(in, "rail.A");
  p.rail.I = param(in, "rail.I");
  p.rail.kappa = param(in, "rail.kappa");
  p.rail.loss_factor = param(in, "rail.loss_factor");
  p.rail.timoshenko = param(in, "rail.model") == 1.0;
  p.fastener.stiffness = param(in, "fastener.stiffness");
  p.fastener.loss_factor = param(in, "fastener.loss_factor");
  p.fastener.dashpot = param(in, "fastener.dashpot");
  t.fastener_spacing = param(in, "fastener.spacing");
  t.fasteners_per_slab = static_cast<int>(param(in, "fastener.per_slab"));
  t.fastener_first_offset = param(in, "fastener.first_offset");
  p.slab.length = param(in, "slab.length");
  t.slab_gap = param(in, "slab.gap");
  p.slab.E = param(in, "slab.E");
  p.slab.rho = param(in, "slab.rho");
  p.slab.width_half = param(in, "slab.width_half");
  p.slab.thickness = param(in, "slab.thickness");
  p.slab.loss_factor = param(in, "slab.loss_factor");
  const int type = static_cast<int>(param(in, "support.type"));
  p.support = type == 1 ? st::SupportType::SeparateSlabs : type == 2 ? st::SupportType::ContinuousSlab : st::SupportType::Sleepers;
  p.layer.stiffness_per_length = param(in, "support.stiffness_per_length");
  p.layer.loss_factor = param(in, "support.loss_factor");
  p.layer.dashpot_per_length = param(in, "support.dashpot_per_length");
  p.sleeper.mass = param(in, "sleeper.mass");
  p.sleeper.ballast_stiffness = param(in, "sleeper.ballast_stiffness");
  p.sleeper.ballast_loss_factor = param(in, "sleeper.ballast_loss_factor");
  p.sleeper.ballast_dashpot = param(in, "sleeper.ballast_dashpot");
  return t;
}

st::KernelOptions kernel_options(const Instance& in) {
  st::KernelOptions o;
  o.dt = param(in, "internal_step");
  o.length = param(in, "kernel_length");
  o.f_max = param(in, "frequency_limit");
  o.phases = static_cast<int>(param(in, "kernel_phases"));
  o.n_harmonics = static_cast<int>(param(in, "kernel_harmonics"));
  o.threads = static_cast<int>(param(in, "kernel_threads"));
  return o;
}

std::string cache_dir() {
  std::string dir;
  if (const char* d = std::getenv("SLABTRACK_CACHE_DIR"); d && *d) dir = d;
  else if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) dir = std::string(x) + "/slabtrack";
  else if (const char* h = std::getenv("HOME"); h && *h) dir = std::string(h) + "/.cache/slabtrack";
  else return "";
  // mkdir -p
  for (std::size_t i = 1; i <= dir.size(); ++i)
    if (i == dir.size() || dir[i] == '/') {
      const std::string part = dir.substr(0, i);
      if (::mkdir(part.c_str(), 0755) != 0 && errno != EEXIST) return "";
    }
  return dir;
}

// Builds (or loads) the kernel for the current parameters and a fresh unit with the current inputs.
// Throws the core's ParameterError naming the bad parameter.
void build_unit(Instance& in) {
  const st::TrackParams hysteretic = st::build_track(track_inputs(in));
  const double f_ref = param(in, "damping_reference_frequency");
  const st::TrackParams tp = st::kelvin_voigt_equivalent(hysteretic, f_ref);
  const double v = param(in, "speed");
  const st::KernelOptions opt = kernel_options(in);
  st::validate(opt);
  const int N = wheels(in);
  std::vector<double> wheel_offsets(N, 0.0), preload(N);
  for (int i = 1; i < N; ++i) wheel_offsets[i] = get_value(in, fmu::contact_vr(fmu::ContactVar::WheelOffset, i), fmu::Type::Real);
  for (int i = 0; i < N; ++i) preload[i] = get_value(in, fmu::contact_vr(fmu::ContactVar::InitialForce, i), fmu::Type::Real);
  st::ContactKernels contacts;
  contacts.wheel_offsets = wheel_offsets;
  const std::vector<double> offsets = st::pair_offsets(wheel_offsets, contacts.pair);
  std::string key;
  for (double xi : offsets) key += st::kernel_key(tp, v, opt, xi);
  if (in.kernels.empty() || key != in.kernel_key) {
    const bool use_cache = param(in, "kernel_cache") != 0.0;
    const std::string dir = use_cache ? cache_dir() : "";
    std::vector<std::shared_ptr<const st::MovingKernel>> ks(offsets.size());
    std::vector<double> missing;
    for (std::size_t q = 0; q < offsets.size(); ++q) {
      if (!dir.empty()) {
        const std::string kq = st::kernel_key(tp, v, opt, offsets[q]);
        const auto t0 = std::chrono::steady_clock::now();
        ks[q] = st::load_kernel(dir, kq);
        if (ks[q])
          in.log(fmi2OK, "logKernel",
                 fmt("kernel (offset %g m) loaded from %s in %.3f s", offsets[q], st::kernel_file(dir, kq).c_str(),
                     std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()));
      }
      if (!ks[q]) missing.push_back(offsets[q]);
    }
    if (!missing.empty()) {
      const st::TrackModel model(tp);
      if (!(v < model.critical_speed()))
        throw st::ParameterError("speed", "a speed below the critical speed " + std::to_string(model.critical_speed()) + " m/s", v);
      const auto t0 = std::chrono::steady_clock::now();
      const auto built = st::MovingKernel::build(model, v, opt, missing);
      const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      in.log(fmi2OK, "logKernel",
             fmt("%zu kernel(s) built in %.2f s: %d phases x %d lags of %g s, speed %g m/s, %d carriers solved", built.size(), secs,
                 built[0]->phases(), built[0]->lags(), built[0]->dt(), v, built[0]->carriers_solved()));
      std::size_t next = 0;
      for (std::size_t q = 0; q < offsets.size(); ++q) {
        if (ks[q]) continue;
        ks[q] = built[next++];
        if (!dir.empty()) {
          const std::string kq = st::kernel_key(tp, v, opt, offsets[q]);
          if (st::save_kernel(dir, kq, *ks[q])) in.log(fmi2OK, "logKernel", "kernel cached as " + st::kernel_file(dir, kq));
          else in.log(fmi2Warning, "logStatusWarning", "could not write the kernel cache in " + dir);
        }
      }
    }
    in.kernels = ks;
    in.kernel_key = key;
  }
  contacts.kernels = in.kernels;
  auto unit = std::make_unique<st::TrackUnit>(std::move(contacts), v, param(in, "position_tolerance"));
  for (int i = 0; i < N; ++i) unit->set_force(i, get_value(in, fmu::contact_vr(fmu::ContactVar::Force, i), fmu::Type::Real));
  unit->set_position(get_value(in, fmu::vr::contact_position, fmu::Type::Real));
  unit->start(in.t_start, preload);
  in.values[in.table->find(fmu::vr::cell_length, fmu::Type::Real)] = tp.cell_length;
  in.unit = std::move(unit);
}

// Runs f, translating exceptions into fmi2Error with the message.
template <class F>
fmi2Status guarded(Instance* in, const char* fn, F&& f) {
  try {
    return f();
  } catch (const st::ParameterError& e) {
    // The core names kernel options kernel.<field>; the FMU's variables have their own names.
    std::string msg = e.what();
    static const char* const names[][2] = {{"kernel.dt", "internal_step"},         {"kernel.length", "kernel_length"},
                                           {"kernel.f_max", "frequency_limit"},    {"kernel.phases", "kernel_phases"},
                                           {"kernel.n_harmonics", "kernel_harmonics"}, {"kernel.threads", "kernel_threads"}};
    for (const auto& n : names)
      for (auto at = msg.find(n[0]); at != std::string::npos; at = msg.find(n[0], at)) msg.replace(at, std::strlen(n[0]), n[1]);
    return in->error(std::string(fn) + ": parameter " + msg);
  } catch (const st::InputError& e) {
    return in->error(std::string(fn) + ": " + e.what());
  } catch (const st::NumericalError& e) {
    return in->error(std::string(fn) + ": numerical failure: " + e.what());
  } catch (const std::bad_alloc&) {
    return in->error(std::string(fn) + ": out of memory");
  } catch (const std::exception& e) {
    return in->error(std::string(fn) + ": " + e.what());
  } catch (...) {
    return in->error(std::string(fn) + ": unknown failure");
  }
}

// ------------------------------------------------------------------ resources
std::string uri_to_path(const char* uri) {
  if (!uri) return "";
  std::string s(uri);
  if (s.rfind("file://localhost/", 0) == 0) s = s.substr(16);
  else if (s.rfind("file:///", 0) == 0) s = s.substr(7);
  else if (s.rfind("file:/", 0) == 0) s = s.substr(5);
  else return "";
  std::string out;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '%' && i + 2 < s.size()) {
      out += static_cast<char>(std::strtol(s.substr(i + 1, 2).c_str(), nullptr, 16));
      i += 2;
    } else {
      out += s[i];
    }
  }
  while (out.size() > 1 && out.back() == '/') out.pop_back();
  return out;
}

// resources/start_values.txt: "name = value" lines ('#' comments) that replace the start values
// (written by `slabtrack fmu -p TRACK.json` together with the same start values in the XML).
bool read_start_values(Instance& in, std::string& problem) {
  if (in.resources.empty()) return true;
  std::ifstream f(in.resources + "/start_values.txt");
  if (!f) return true;
  std::string line;
  int n = 0;
  while (std::getline(f, line)) {
    ++n;
    const auto hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    const auto eq = line.find('=');
    auto trim = [](std::string s) {
      const auto a = s.find_first_not_of(" \t\r"), b = s.find_last_not_of(" \t\r");
      return a == std::string::npos ? std::string() : s.substr(a, b - a + 1);
    };
    if (trim(line).empty()) continue;
    if (eq == std::string::npos) {
      problem = fmt("start_values.txt line %d: expected \"name = value\", got \"%s\"", n, line.c_str());
      return false;
    }
    const std::string name = trim(line.substr(0, eq)), text = trim(line.substr(eq + 1));
    const int i = in.table->find(name);
    if (i < 0 || in.table->vars[i].causality != fmu::Causality::Parameter) {
      problem = fmt("start_values.txt line %d: expected the name of a parameter, got \"%s\"", n, name.c_str());
      return false;
    }
    char* end = nullptr;
    const double x = std::strtod(text.c_str(), &end);
    if (text.empty() || *end != '\0' || !std::isfinite(x)) {
      problem = fmt("start_values.txt line %d: expected a finite number for %s, got \"%s\"", n, name.c_str(), text.c_str());
      return false;
    }
    in.start[i] = x;
  }
  return true;
}

// ------------------------------------------------------------------ set/get helpers
std::string range_text(const fmu::Variable& v) {
  return fmt("[%s, %s]", std::isfinite(v.min) ? fmt("%.17g", v.min).c_str() : "-inf",
             std::isfinite(v.max) ? fmt("%.17g", v.max).c_str() : "inf");
}

fmi2Status set_value(Instance* in, const char* fn, fmu::Type type, fmi2ValueReference r, double x) {
  const int i = in->table->find(r, type);
  if (i < 0) return in->error(fmt("%s: no variable of this type has value reference %u", fn, r));
  const fmu::Variable& v = in->table->vars[i];
  if (v.causality == fmu::Causality::Output || v.causality == fmu::Causality::CalculatedParameter)
    return in->error(fmt("%s: %s is an %s and cannot be set", fn, v.name,
                         v.causality == fmu::Causality::Output ? "output" : "calculated parameter"));
  const bool running = in->state & (kStepComplete | kTerminated);
  if (running && v.causality == fmu::Causality::Parameter && v.variability == fmu::Variability::Fixed)
    return in->error(fmt("%s: %s is a fixed parameter: it can only be set before fmi2ExitInitializationMode "
                         "(got %.17g in state \"%s\")", fn, v.name, x, state_name(in->state)));
  if (!std::isfinite(x)) return in->error(fmt("%s: %s: expected a finite value, got %g", fn, v.name, x));
  if ((std::isfinite(v.min) && x < v.min) || (std::isfinite(v.max) && x > v.max))
    return in->error(fmt("%s: %s: expected a value in %s %s, got %.17g", fn, v.name, range_text(v).c_str(), v.unit, x));
  fmu::ContactVar kind;
  int contact;
  const bool force = fmu::decode_contact_vr(r, kind, contact) && kind == fmu::ContactVar::Force;
  if (in->unit) {
    if (force) in->unit->set_force(contact, x);
    else if (r == fmu::vr::contact_position) in->unit->set_position(x);
    else if (running && std::string(v.name) == "position_tolerance") in->unit->set_position_tolerance(x);
    else if (!running && v.causality == fmu::Causality::Parameter && x != in->values[i])
      in->unit.reset();  // a parameter changed during initialization: rebuilt on demand
  }
  in->values[i] = x;
  return fmi2OK;
}

// The unit, built on demand in initialization mode (outputs asked for before exit).
bool ensure_unit(Instance* in) {
  if (!in->unit) build_unit(*in);
  return true;
}

// The kernel output a per-contact output variable reports, and its contact; false if r is none.
bool kernel_output(fmi2ValueReference r, st::KernelOutput& o, int& contact) {
  fmu::ContactVar kind;
  if (!fmu::decode_contact_vr(r, kind, contact)) return false;
  switch (kind) {
    case fmu::ContactVar::RailDisplacement: o = st::KernelOutput::RailDisplacement; return true;
    case fmu::ContactVar::RailVelocity: o = st::KernelOutput::RailVelocity; return true;
    case fmu::ContactVar::SlabDisplacement: o = st::KernelOutput::SlabDisplacement; return true;
    case fmu::ContactVar::PadForce: o = st::KernelOutput::PadForce; return true;
    default: return false;
  }
}

// One output at the current time; only the outputs asked for are computed.
double output_value(const st::TrackUnit& u, fmi2ValueReference r) {
  if (r == fmu::vr::phase) return u.phase();
  st::KernelOutput o;
  int contact;
  return kernel_output(r, o, contact) ? u.output(o, contact) : 0.0;
}

template <class Out>
fmi2Status get_values(Instance* in, const char* fn, fmu::Type type, const fmi2ValueReference vr[], size_t nvr, Out value[],
                      double (*convert)(double)) {
  if (nvr > 0 && (!vr || !value)) return in->error(fmt("%s: expected value reference and value arrays, got a null pointer", fn));
  for (size_t k = 0; k < nvr; ++k) {
    const int i = in->table->find(vr[k], type);
    if (i < 0) return in->error(fmt("%s: no variable of this type has value reference %u", fn, vr[k]));
    const fmu::Variable& v = in->table->vars[i];
    double x = in->values[i];
    if (v.causality == fmu::Causality::Output) {
      if (in->state & kInstantiated)
        return in->error(fmt("%s: output %s is not available before fmi2EnterInitializationMode", fn, v.name));
      ensure_unit(in);
      x = output_value(*in->unit, vr[k]);
      if (!std::isfinite(x)) return in->error(fmt("%s: output %s is not finite (%g)", fn, v.name, x));
    } else if (v.causality == fmu::Causality::CalculatedParameter && !in->unit && !(in->state & kInstantiated)) {
      ensure_unit(in);
      x = in->values[i];
    }
    value[k] = static_cast<Out>(convert(x));
  }
  return fmi2OK;
}

double identity(double x) { return x; }

template <class In>
fmi2Status set_values(Instance* in, const char* fn, fmu::Type type, const fmi2ValueReference vr[], size_t nvr, const In value[]) {
  if (nvr > 0 && (!vr || !value)) return in->error(fmt("%s: expected value reference and value arrays, got a null pointer", fn));
  return guarded(in, fn, [&]() {
    for (size_t k = 0; k < nvr; ++k) {
      double x = static_cast<double>(value[k]);
      if (type == fmu::Type::Boolean) x = value[k] != 0 ? 1.0 : 0.0;
      const fmi2Status s = set_value(in, fn, type, vr[k], x);
      if (s != fmi2OK) return s;
    }
    return fmi2OK;
  });
}

constexpr unsigned kSettable = kInstantiated | kInitialization | kStepComplete;

struct FMUState {
  std::vector<std::uint8_t> unit;
  std::vector<double> values;
  unsigned state = kStepComplete;
};

}  // namespace

// ====================================================================== the FMI functions
extern "C" {

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories, const fmi2String categories[]) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2SetDebugLogging", kAnyState)) return fmi2Error;
  if (nCategories > 0 && !categories) return in->error("fmi2SetDebugLogging: expected a category array, got a null pointer");
  std::set<std::string> enabled;
  for (size_t k = 0; k < nCategories; ++k) {
    const char* name = categories[k];
    const bool known = name && std::any_of(std::begin(kCategories), std::end(kCategories),
                                           [&](const char* c2) { return std::strcmp(c2, name) == 0; });
    if (!known)
      return in->error(fmt("fmi2SetDebugLogging: expected one of logStatusError, logStatusWarning, logFmiCall, logKernel, got \"%s\"",
                           name ? name : "(null)"));
    enabled.insert(name);
  }
  in->logging_on = loggingOn != fmi2False;
  in->enabled = enabled;
  return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID, fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions* functions, fmi2Boolean /*visible*/, fmi2Boolean loggingOn) {
  auto say = [&](const std::string& msg) {
    if (functions && functions->logger)
      functions->logger(functions->componentEnvironment, instanceName ? instanceName : "?", fmi2Error, "logStatusError",
                        as_format(msg).c_str());
  };
  if (!functions || !functions->logger) {
    // Without a logger nothing can be reported; the standard requires one.
    return nullptr;
  }
  if (!instanceName || !*instanceName) {
    say("fmi2Instantiate: expected a non-empty instance name");
    return nullptr;
  }
  if (fmuType != fmi2CoSimulation) {
    say("fmi2Instantiate: expected fmuType fmi2CoSimulation (this FMU has no Model Exchange interface)");
    return nullptr;
  }
  const int n_wheels = fmu::wheels_from_guid(fmuGUID);
  if (n_wheels == 0) {
    say(fmt("fmi2Instantiate: expected GUID %s (one contact; the last two hex digits count the contacts), got %s", fmu::kGuid,
            fmuGUID ? fmuGUID : "(null)"));
    return nullptr;
  }
  Instance* in = nullptr;
  try {
    in = new Instance;
    in->name = instanceName;
    in->cb = *functions;
    in->logging_on = loggingOn != fmi2False;
    in->resources = uri_to_path(fmuResourceLocation);
    in->table = &fmu::variable_table(n_wheels);
    const auto& vars = in->table->vars;
    in->start.resize(vars.size());
    for (std::size_t i = 0; i < vars.size(); ++i) in->start[i] = vars[i].start;
    std::string problem;
    if (!read_start_values(*in, problem)) {
      say("fmi2Instantiate: " + problem);
      delete in;
      return nullptr;
    }
    in->values = in->start;
  } catch (...) {
    say("fmi2Instantiate: out of memory");
    delete in;
    return nullptr;
  }
  in->log(fmi2OK, "logFmiCall", "fmi2Instantiate");
  return in;
}

void fmi2FreeInstance(fmi2Component c) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return;
  in->log(fmi2OK, "logFmiCall", "fmi2FreeInstance");
  delete in;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2SetupExperiment", kInstantiated)) return fmi2Error;
  (void)toleranceDefined;
  (void)tolerance;  // the accuracy is set by the kernel parameters, not by a tolerance
  if (!std::isfinite(startTime)) return in->error(fmt("fmi2SetupExperiment: expected a finite startTime, got %g", startTime));
  if (stopTimeDefined && !(stopTime >= startTime))
    return in->error(fmt("fmi2SetupExperiment: expected stopTime >= startTime = %g, got %g", startTime, stopTime));
  in->t_start = startTime;
  return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2EnterInitializationMode", kInstantiated)) return fmi2Error;
  in->state = kInitialization;
  return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2ExitInitializationMode", kInitialization)) return fmi2Error;
  return guarded(in, "fmi2ExitInitializationMode", [&]() {
    ensure_unit(in);
    in->state = kStepComplete;
    return fmi2OK;
  });
}

fmi2Status fmi2Terminate(fmi2Component c) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2Terminate", kStepComplete)) return fmi2Error;
  in->state = kTerminated;
  return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2Reset", kAnyState)) return fmi2Error;
  // Back to the instantiated state with the start values; the kernel is kept (it is rebuilt only
  // if the parameters differ at the next initialization).
  in->values = in->start;
  in->unit.reset();
  in->t_start = 0.0;
  in->state = kInstantiated;
  return fmi2OK;
}

// ------------------------------------------------------------------ get
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2GetReal", kInstantiated | kInitialization | kStepComplete | kTerminated | kError)) return fmi2Error;
  return guarded(in, "fmi2GetReal", [&]() { return get_values(in, "fmi2GetReal", fmu::Type::Real, vr, nvr, value, identity); });
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2GetInteger", kAnyState)) return fmi2Error;
  return guarded(in, "fmi2GetInteger", [&]() { return get_values(in, "fmi2GetInteger", fmu::Type::Integer, vr, nvr, value, identity); });
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2GetBoolean", kAnyState)) return fmi2Error;
  return guarded(in, "fmi2GetBoolean", [&]() { return get_values(in, "fmi2GetBoolean", fmu::Type::Boolean, vr, nvr, value, identity); });
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2GetString", kAnyState)) return fmi2Error;
  (void)value;
  if (nvr > 0) return in->error(fmt("fmi2GetString: this FMU has no String variables (value reference %u)", vr ? vr[0] : 0u));
  return fmi2OK;
}

// ------------------------------------------------------------------ set

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2SetReal", kSettable)) return fmi2Error;
  return set_values(in, "fmi2SetReal", fmu::Type::Real, vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2SetInteger", kSettable)) return fmi2Error;
  return set_values(in, "fmi2SetInteger", fmu::Type::Integer, vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2SetBoolean", kSettable)) return fmi2Error;
  return set_values(in, "fmi2SetBoolean", fmu::Type::Boolean, vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2SetString", kSettable)) return fmi2Error;
  (void)value;
  if (nvr > 0) return in->error(fmt("fmi2SetString: this FMU has no String variables (value reference %u)", vr ? vr[0] : 0u));
  return fmi2OK;
}

// ------------------------------------------------------------------ FMU state
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* FMUstate) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2GetFMUstate", kStepComplete)) return fmi2Error;
  if (!FMUstate) return in->error("fmi2GetFMUstate: expected a pointer to an FMU state, got a null pointer");
  return guarded(in, "fmi2GetFMUstate", [&]() {
    auto* s = static_cast<FMUState*>(*FMUstate);
    if (!s) s = new FMUState;
    in->unit->serialize(s->unit);  // reuses the buffer of a state that is overwritten
    s->values = in->values;
    s->state = in->state;
    *FMUstate = s;
    return fmi2OK;
  });
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2SetFMUstate", kStepComplete | kError)) return fmi2Error;
  if (!FMUstate) return in->error("fmi2SetFMUstate: expected an FMU state from fmi2GetFMUstate, got a null pointer");
  return guarded(in, "fmi2SetFMUstate", [&]() {
    const auto* s = static_cast<const FMUState*>(FMUstate);
    if (!in->unit) return in->error("fmi2SetFMUstate: this instance has not been initialized (no kernel to restore into)");
    if (s->values.size() != in->values.size()) return in->error("fmi2SetFMUstate: expected a state of this FMU");
    in->unit->restore(s->unit);
    in->values = s->values;
    in->state = kStepComplete;
    return fmi2OK;
  });
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* FMUstate) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2FreeFMUstate", kAnyState)) return fmi2Error;
  if (!FMUstate) return fmi2OK;
  delete static_cast<FMUState*>(*FMUstate);
  *FMUstate = nullptr;
  return fmi2OK;
}

namespace {
// Serialized FMU state: "SLABFMUS", version, the variable values, then the unit's own bytes.
constexpr char kFmuStateMagic[8] = {'S', 'L', 'A', 'B', 'F', 'M', 'U', 'S'};
constexpr std::uint32_t kFmuStateVersion = 1;

std::vector<std::uint8_t> to_bytes(const FMUState& s) {
  std::vector<std::uint8_t> b(8);
  std::memcpy(b.data(), kFmuStateMagic, 8);
  auto put = [&](const void* p, std::size_t n) {
    const auto* q = static_cast<const std::uint8_t*>(p);
    b.insert(b.end(), q, q + n);
  };
  const std::uint32_t version = kFmuStateVersion;
  const std::uint64_t nv = s.values.size(), nu = s.unit.size();
  put(&version, sizeof version);
  put(&nv, sizeof nv);
  put(s.values.data(), nv * sizeof(double));
  put(&nu, sizeof nu);
  put(s.unit.data(), nu);
  return b;
}
}  // namespace

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t* size) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2SerializedFMUstateSize", kAnyState)) return fmi2Error;
  if (!FMUstate || !size) return in->error("fmi2SerializedFMUstateSize: expected an FMU state and a size pointer, got a null pointer");
  return guarded(in, "fmi2SerializedFMUstateSize", [&]() {
    *size = to_bytes(*static_cast<const FMUState*>(FMUstate)).size();
    return fmi2OK;
  });
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2SerializeFMUstate", kAnyState)) return fmi2Error;
  if (!FMUstate || !serializedState) return in->error("fmi2SerializeFMUstate: expected an FMU state and a buffer, got a null pointer");
  return guarded(in, "fmi2SerializeFMUstate", [&]() {
    const auto b = to_bytes(*static_cast<const FMUState*>(FMUstate));
    if (size < b.size()) return in->error(fmt("fmi2SerializeFMUstate: expected a buffer of %zu bytes, got %zu", b.size(), size));
    std::memcpy(serializedState, b.data(), b.size());
    return fmi2OK;
  });
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size, fmi2FMUstate* FMUstate) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2DeSerializeFMUstate", kAnyState)) return fmi2Error;
  if (!serializedState || !FMUstate) return in->error("fmi2DeSerializeFMUstate: expected a buffer and a state pointer, got a null pointer");
  return guarded(in, "fmi2DeSerializeFMUstate", [&]() {
    const auto* p = reinterpret_cast<const std::uint8_t*>(serializedState);
    std::size_t at = 0;
    auto take = [&](void* dst, std::size_t n) {
      if (at + n > size) throw st::InputError(fmt("serialized FMU state: truncated at byte %zu of %zu", at, size));
      std::memcpy(dst, p + at, n);
      at += n;
    };
    char magic[8];
    take(magic, 8);
    if (std::memcmp(magic, kFmuStateMagic, 8) != 0) return in->error("fmi2DeSerializeFMUstate: expected a serialized SlabTrack FMU state");
    std::uint32_t version;
    take(&version, sizeof version);
    if (version != kFmuStateVersion)
      return in->error(fmt("fmi2DeSerializeFMUstate: expected state version %u, got %u", kFmuStateVersion, version));
    std::uint64_t nv, nu;
    take(&nv, sizeof nv);
    if (nv != in->values.size())
      return in->error(fmt("fmi2DeSerializeFMUstate: expected %zu variables, got %llu", in->values.size(), (unsigned long long)nv));
    auto s = std::make_unique<FMUState>();
    s->values.resize(nv);
    take(s->values.data(), nv * sizeof(double));
    take(&nu, sizeof nu);
    if (nu > size) throw st::InputError("serialized FMU state: bad unit length");
    s->unit.resize(nu);
    take(s->unit.data(), nu);
    if (at != size) return in->error(fmt("fmi2DeSerializeFMUstate: %zu trailing bytes", size - at));
    delete static_cast<FMUState*>(*FMUstate);
    *FMUstate = s.release();
    return fmi2OK;
  });
}

// ------------------------------------------------------------------ directional derivative
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2GetDirectionalDerivative", kInitialization | kStepComplete)) return fmi2Error;
  if ((nUnknown && (!vUnknown_ref || !dvUnknown)) || (nKnown && (!vKnown_ref || !dvKnown)))
    return in->error("fmi2GetDirectionalDerivative: expected reference and value arrays, got a null pointer");
  return guarded(in, "fmi2GetDirectionalDerivative", [&]() {
    ensure_unit(in);
    // The knowns: the contact forces (j) and the position (-1).
    std::vector<int> known(nKnown);
    for (size_t k = 0; k < nKnown; ++k) {
      fmu::ContactVar kind;
      int j;
      if (vKnown_ref[k] == fmu::vr::contact_position) known[k] = -1;
      else if (fmu::decode_contact_vr(vKnown_ref[k], kind, j) && kind == fmu::ContactVar::Force && j < wheels(*in)) known[k] = j;
      else
        return in->error(fmt("fmi2GetDirectionalDerivative: expected the inputs (the contact forces or contact_position) as knowns, "
                             "got value reference %u", vKnown_ref[k]));
    }
    for (size_t u = 0; u < nUnknown; ++u) {
      const fmi2ValueReference r = vUnknown_ref[u];
      st::KernelOutput o = st::KernelOutput::RailDisplacement;
      int i = 0;
      const bool is_phase = r == fmu::vr::phase;
      if (!is_phase && !(kernel_output(r, o, i) && i < wheels(*in)))
        return in->error(fmt("fmi2GetDirectionalDerivative: expected an output as unknown, got value reference %u", r));
      double d = 0.0;
      for (size_t k = 0; k < nKnown; ++k) {
        if (known[k] >= 0) {
          if (!is_phase) d += in->unit->feedthrough(o, i, known[k]) * dvKnown[k];
        } else {
          d += (is_phase ? 1.0 : in->unit->position_derivative(o, i)) * dvKnown[k];
        }
      }
      dvUnknown[u] = d;
    }
    return fmi2OK;
  });
}

// ------------------------------------------------------------------ co-simulation
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2SetRealInputDerivatives", kInitialization | kStepComplete)) return fmi2Error;
  if (nvr && (!vr || !order || !value)) return in->error("fmi2SetRealInputDerivatives: expected arrays, got a null pointer");
  return guarded(in, "fmi2SetRealInputDerivatives", [&]() {
    ensure_unit(in);
    for (size_t k = 0; k < nvr; ++k) {
      if (order[k] != 1)
        return in->error(fmt("fmi2SetRealInputDerivatives: expected derivative order 1 (the inputs are interpolated linearly), got %d",
                             order[k]));
      fmu::ContactVar kind;
      int j;
      if (fmu::decode_contact_vr(vr[k], kind, j) && kind == fmu::ContactVar::Force && j < wheels(*in))
        in->unit->set_force_derivative(j, value[k]);
      else if (vr[k] == fmu::vr::contact_position) in->unit->set_position_derivative(value[k]);
      else
        return in->error(fmt("fmi2SetRealInputDerivatives: expected an input (a contact force or contact_position), got value reference %u",
                             vr[k]));
    }
    return fmi2OK;
  });
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  (void)vr;
  (void)order;
  (void)value;
  if (!check(in, "fmi2GetRealOutputDerivatives", kStepComplete)) return fmi2Error;
  if (nvr == 0) return fmi2OK;
  return in->error("fmi2GetRealOutputDerivatives: this FMU provides no output derivatives (maxOutputDerivativeOrder = 0); "
                   "rail_velocity is the derivative of rail_displacement");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean /*noSetFMUStatePriorToCurrentPoint*/) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!(in->state & kStepComplete)) {
    return in->error(fmt("fmi2DoStep: not allowed in state \"%s\" (allowed in: %s)", state_name(in->state), state_name(kStepComplete)));
  }
  return guarded(in, "fmi2DoStep", [&]() {
    in->unit->step(currentCommunicationPoint, communicationStepSize);
    return fmi2OK;
  });
}

fmi2Status fmi2CancelStep(fmi2Component c) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  return in->error("fmi2CancelStep: fmi2DoStep never runs asynchronously here (canRunAsynchronuously = false)");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* value) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2GetStatus", kStepComplete | kError | kTerminated)) return fmi2Error;
  if (!value) return in->error("fmi2GetStatus: expected a status pointer, got a null pointer");
  if (s == fmi2DoStepStatus) {
    *value = in->state == kError ? fmi2Error : fmi2OK;
    return fmi2OK;
  }
  return in->error(fmt("fmi2GetStatus: expected fmi2DoStepStatus, got status kind %d", static_cast<int>(s)));
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* value) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (!check(in, "fmi2GetRealStatus", kStepComplete | kError | kTerminated)) return fmi2Error;
  if (!value) return in->error("fmi2GetRealStatus: expected a value pointer, got a null pointer");
  if (s == fmi2LastSuccessfulTime && in->unit) {
    *value = in->unit->time();
    return fmi2OK;
  }
  return in->error(fmt("fmi2GetRealStatus: expected fmi2LastSuccessfulTime, got status kind %d", static_cast<int>(s)));
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* value) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  (void)value;
  return in->error(fmt("fmi2GetIntegerStatus: no integer status is provided (kind %d)", static_cast<int>(s)));
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* value) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  if (s == fmi2Terminated && value) {
    *value = fmi2False;  // the track never asks to stop the simulation
    return fmi2OK;
  }
  return in->error(fmt("fmi2GetBooleanStatus: expected fmi2Terminated, got status kind %d", static_cast<int>(s)));
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* value) {
  auto* in = static_cast<Instance*>(c);
  if (!in) return fmi2Error;
  (void)value;
  return in->error(fmt("fmi2GetStringStatus: no string status is provided (kind %d)", static_cast<int>(s)));
}

// ------------------------------------------------------------------ not FMI: the description
// The <ModelVariables> and <ModelStructure> elements and the GUID of this model with `wheels`
// contacts, as "GUID\nMODEL_VARIABLES\nMODEL_STRUCTURE": `slabtrack fmu --wheels` splices them into
// modelDescription.xml, so the XML of a multi-contact FMU comes from the binary that serves it.
// Writes at most capacity bytes (NUL-terminated) and returns the length needed without the NUL;
// 0 for a bad count.
__attribute__((visibility("default"))) size_t slabtrack_describe(int wheels, char* buffer, size_t capacity) {
  if (wheels < 1 || wheels > fmu::kMaxWheels) return 0;
  try {
    const std::string text = fmu::guid(wheels) + "\n" + fmu::model_variables_xml(wheels) + "\n" + fmu::model_structure_xml(wheels);
    if (buffer && capacity > 0) {
      const size_t n = std::min(capacity - 1, text.size());
      std::memcpy(buffer, text.data(), n);
      buffer[n] = '\0';
    }
    return text.size();
  } catch (...) {
    return 0;
  }
}

}  // extern "C"
