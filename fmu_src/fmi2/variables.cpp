#include "variables.hpp"

#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <memory>
#include <mutex>

namespace slabtrack::fmu {

const char* const kGuid = "{8c4e810f-3df3-4a00-8276-5b1a7c3d2e01}";
const char* const kModelIdentifier = "SlabTrack";

namespace {
constexpr double kNone = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();
using T = Type;
using C = Causality;
using V = Variability;
}  // namespace

namespace {
// The single-contact variables; the per-contact ones are expanded by variable_table().
const std::vector<Variable>& base_variables() {
  // Start values: the default track (shared/params/default_track.json) and the numerical defaults
  // of docs/fmu.md. Ranges: what the core accepts (it checks the rest when the kernel is built).
  static const std::vector<Variable> vars = {
      {vr::contact_force, "contact_force", T::Real, C::Input, V::Continuous, "N", "", 0.0, -kInf, kInf,
       "wheel/rail contact force on the rail, positive pressing the rail down"},
      {vr::contact_position, "contact_position", T::Real, C::Input, V::Continuous, "m", "", 0.0, -kInf, kInf,
       "contact position along the track (the cell starts with a slab at x = 0)"},
      {vr::rail_displacement, "rail_displacement", T::Real, C::Output, V::Continuous, "m", "", 0.0, kNone, kNone,
       "rail displacement at the contact point, positive down"},
      {vr::rail_velocity, "rail_velocity", T::Real, C::Output, V::Continuous, "m/s", "", 0.0, kNone, kNone,
       "rail velocity at the contact point, positive down"},
      {vr::slab_displacement, "slab_displacement", T::Real, C::Output, V::Continuous, "m", "", 0.0, kNone, kNone,
       "support (slab or sleeper) displacement under the rail seat nearest the contact, positive down"},
      {vr::pad_force, "pad_force", T::Real, C::Output, V::Continuous, "N", "", 0.0, kNone, kNone,
       "force in the fastener nearest the contact, positive compressing the pad"},
      {vr::phase, "phase", T::Real, C::Output, V::Continuous, "m", "", 0.0, kNone, kNone,
       "contact position within the cell, in [0, cell_length)"},
      {vr::cell_length, "cell_length", T::Real, C::CalculatedParameter, V::Fixed, "m", "", 6.5, kNone, kNone,
       "track period: slab.length + slab.gap (separate slabs), fastener.per_slab * fastener.spacing otherwise"},
      {vr::wheels, "wheels", T::Integer, C::CalculatedParameter, V::Fixed, "", "", 1, kNone, kNone,
       "number of contacts on the rail (structural: fixed when the FMU is written, `slabtrack fmu --wheels`)"},
      // ---- the load
      {100, "speed", T::Real, C::Parameter, V::Fixed, "m/s", "", 83.33, 0.0, kInf,
       "contact speed the moving Green's function is built for (0: a standing load)"},
      // ---- rail
      {110, "rail.E", T::Real, C::Parameter, V::Fixed, "Pa", "", 205.9e9, 0.0, kInf, "Young's modulus of the rail"},
      {111, "rail.G", T::Real, C::Parameter, V::Fixed, "Pa", "", 79.2e9, 0.0, kInf, "shear modulus of the rail"},
      {112, "rail.rho", T::Real, C::Parameter, V::Fixed, "kg/m3", "", 7850.0, 0.0, kInf, "density of the rail"},
      {113, "rail.A", T::Real, C::Parameter, V::Fixed, "m2", "", 7.745e-3, 0.0, kInf, "rail cross-section area"},
      {114, "rail.I", T::Real, C::Parameter, V::Fixed, "m4", "", 3.217e-5, 0.0, kInf, "rail second moment of area, vertical bending"},
      {115, "rail.kappa", T::Real, C::Parameter, V::Fixed, "1", "", 0.4, 0.0, 1.0, "Timoshenko shear coefficient"},
      {116, "rail.loss_factor", T::Real, C::Parameter, V::Fixed, "1", "", 0.01, 0.0, 10.0,
       "loss factor of the rail (as a Kelvin-Voigt dashpot matched at damping_reference_frequency)"},
      {117, "rail.model", T::Enumeration, C::Parameter, V::Fixed, "", "BeamTheory", 1, 1, 2, "beam theory of the rail"},
      // ---- fasteners
      {120, "fastener.stiffness", T::Real, C::Parameter, V::Fixed, "N/m", "", 60e6, 0.0, kInf, "vertical stiffness of one fastener"},
      {121, "fastener.loss_factor", T::Real, C::Parameter, V::Fixed, "1", "", 0.25, 0.0, 10.0, "loss factor of the fastener"},
      {122, "fastener.dashpot", T::Real, C::Parameter, V::Fixed, "N.s/m", "", 0.0, 0.0, kInf, "viscous damping of one fastener"},
      {123, "fastener.spacing", T::Real, C::Parameter, V::Fixed, "m", "", 0.65, 0.0, kInf, "fastener spacing"},
      {124, "fastener.per_slab", T::Integer, C::Parameter, V::Fixed, "", "", 10, 1, 1000, "fasteners per cell (per slab)"},
      {125, "fastener.first_offset", T::Real, C::Parameter, V::Fixed, "m", "", 0.3, 0.0, kInf,
       "position of the first fastener from the cell (slab) start"},
      // ---- slab
      {130, "slab.length", T::Real, C::Parameter, V::Fixed, "m", "", 6.45, 0.0, kInf, "slab length"},
      {131, "slab.gap", T::Real, C::Parameter, V::Fixed, "m", "", 0.05, 0.0, kInf, "joint gap between separate slabs"},
      {132, "slab.E", T::Real, C::Parameter, V::Fixed, "Pa", "", 36e9, 0.0, kInf, "Young's modulus of the slab"},
      {133, "slab.rho", T::Real, C::Parameter, V::Fixed, "kg/m3", "", 2500.0, 0.0, kInf, "density of the slab"},
      {134, "slab.width_half", T::Real, C::Parameter, V::Fixed, "m", "", 1.275, 0.0, kInf, "half of the slab width (half track)"},
      {135, "slab.thickness", T::Real, C::Parameter, V::Fixed, "m", "", 0.2, 0.0, kInf, "slab thickness"},
      {136, "slab.loss_factor", T::Real, C::Parameter, V::Fixed, "1", "", 0.02, 0.0, 10.0, "loss factor of the slab"},
      // ---- support
      {140, "support.type", T::Enumeration, C::Parameter, V::Fixed, "", "SupportType", 1, 1, 3, "what the fasteners stand on"},
      {141, "support.stiffness_per_length", T::Real, C::Parameter, V::Fixed, "N/m2", "", 1.2e9, 0.0, kInf,
       "elastic layer under the half slab, per unit length"},
      {142, "support.loss_factor", T::Real, C::Parameter, V::Fixed, "1", "", 0.2, 0.0, 10.0, "loss factor of the elastic layer"},
      {143, "support.dashpot_per_length", T::Real, C::Parameter, V::Fixed, "N.s/m2", "", 0.0, 0.0, kInf,
       "viscous damping of the elastic layer per unit length"},
      {150, "sleeper.mass", T::Real, C::Parameter, V::Fixed, "kg", "", 150.0, 0.0, kInf, "sleeper mass per rail seat"},
      {151, "sleeper.ballast_stiffness", T::Real, C::Parameter, V::Fixed, "N/m", "", 1e8, 0.0, kInf, "ballast stiffness per rail seat"},
      {152, "sleeper.ballast_loss_factor", T::Real, C::Parameter, V::Fixed, "1", "", 1.0, 0.0, 10.0, "ballast loss factor"},
      {153, "sleeper.ballast_dashpot", T::Real, C::Parameter, V::Fixed, "N.s/m", "", 0.0, 0.0, kInf, "ballast viscous damping"},
      // ---- numerical settings (docs/fmu.md, convergence study)
      {200, "internal_step", T::Real, C::Parameter, V::Fixed, "s", "", 1e-4, 1e-6, 1e-2, "internal time step dt"},
      {201, "kernel_length", T::Real, C::Parameter, V::Fixed, "s", "", 0.1, 1e-3, 10.0, "memory T of the moving Green's function"},
      {202, "frequency_limit", T::Real, C::Parameter, V::Fixed, "Hz", "", 0.0, 0.0, kInf,
       "highest frequency of the kernel; 0 = the Nyquist frequency 1/(2 internal_step)"},
      {203, "kernel_phases", T::Integer, C::Parameter, V::Fixed, "", "", 200, 1, 4096, "phase samples of the kernel over one cell"},
      {204, "kernel_harmonics", T::Integer, C::Parameter, V::Fixed, "", "", 60, 0, 10000, "rail harmonics |n| <= N of the kernel"},
      {205, "damping_reference_frequency", T::Real, C::Parameter, V::Fixed, "Hz", "", 500.0, 0.0, kInf,
       "frequency at which the Kelvin-Voigt dashpots give the loss factors"},
      {206, "kernel_threads", T::Integer, C::Parameter, V::Fixed, "", "", 0, 0, 1024, "threads for the kernel build (0: all cores)"},
      {207, "kernel_cache", T::Boolean, C::Parameter, V::Fixed, "", "", 1, 0, 1,
       "keep kernels on disk ($SLABTRACK_CACHE_DIR, else ~/.cache/slabtrack)"},
      {208, "position_tolerance", T::Real, C::Parameter, V::Tunable, "m", "", 0.01, 0.0, 1000.0,
       "allowed deviation of a new contact_position from the previous one advanced at the speed"},
      {209, "initial_force", T::Real, C::Parameter, V::Fixed, "N", "", 0.0, -1e8, 1e8,
       "constant contact force before the start time: the track starts statically deflected under it (0: undeflected)"},
  };
  return vars;
}

constexpr double kMultiContactKernelLength = 0.2;  // [s]

// Default offsets of contacts 2.. from contact 1 [m]: the wheels of a two-axle bogie, then the
// next bogie of a 25 m car (bogie centres 17.5 m apart), repeated car by car.
double default_offset(int i) {
  const double in_car[4] = {0.0, 2.5, 17.5, 20.0};
  return 25.0 * (i / 4) + in_car[i % 4];
}

std::unique_ptr<VariableTable> make_table(int wheels) {
  auto t = std::make_unique<VariableTable>();
  t->wheels = wheels;
  auto keep = [&](std::string x) { t->text.push_back(std::move(x)); return t->text.back().c_str(); };
  const bool many = wheels > 1;
  for (const Variable& b : base_variables()) {
    ContactVar kind;
    int contact;
    if (!decode_contact_vr(b.vr, kind, contact)) {
      Variable v = b;
      if (b.vr == vr::wheels) v.start = wheels;
      // Several contacts: a longer memory by default. The response of a wheel 15-20 m away
      // arrives late near 200-300 Hz; at 0.1 s the cross terms there are 1.5-3 % off, at 0.2 s
      // within 3e-3 (docs/fmu.md, "Several contacts").
      if (many && std::string(b.name) == "kernel_length") v.start = kMultiContactKernelLength;
      if (many && b.vr == vr::contact_position) v.description = "position of contact 1 along the track (contact i is at contact_position + wheel_offset[i]; the cell starts with a slab at x = 0)";
      if (many && b.vr == vr::phase) v.description = "position of contact 1 within the cell, in [0, cell_length)";
      t->vars.push_back(v);
      if (many && b.vr == vr::wheels)
        for (int i = 1; i < wheels; ++i) {
          Variable w{contact_vr(ContactVar::WheelOffset, i), keep("wheel_offset[" + std::to_string(i + 1) + "]"), T::Real,
                     C::Parameter, V::Fixed, "m", "", default_offset(i), -1e4, 1e4,
                     keep("position of contact " + std::to_string(i + 1) + " relative to contact 1 along the track (> 0: ahead)")};
          t->vars.push_back(w);
        }
      continue;
    }
    for (int i = 0; i < wheels; ++i) {
      Variable v = b;
      v.vr = contact_vr(kind, i);
      if (many) {
        v.name = keep(std::string(b.name) + "[" + std::to_string(i + 1) + "]");
        v.description = keep(std::string(b.description) + " (contact " + std::to_string(i + 1) + ")");
      }
      t->vars.push_back(v);
    }
  }
  return t;
}
}  // namespace

std::uint32_t contact_vr(ContactVar kind, int contact) {
  if (contact == 0) {
    switch (kind) {
      case ContactVar::Force: return vr::contact_force;
      case ContactVar::RailDisplacement: return vr::rail_displacement;
      case ContactVar::RailVelocity: return vr::rail_velocity;
      case ContactVar::SlabDisplacement: return vr::slab_displacement;
      case ContactVar::PadForce: return vr::pad_force;
      case ContactVar::InitialForce: return vr::initial_force;
      case ContactVar::WheelOffset: return 0;  // contact 0 is the origin: no variable
    }
  }
  return 1000u + 16u * static_cast<std::uint32_t>(contact) + static_cast<std::uint32_t>(kind);
}

bool decode_contact_vr(std::uint32_t r, ContactVar& kind, int& contact) {
  contact = 0;
  switch (r) {
    case vr::contact_force: kind = ContactVar::Force; return true;
    case vr::rail_displacement: kind = ContactVar::RailDisplacement; return true;
    case vr::rail_velocity: kind = ContactVar::RailVelocity; return true;
    case vr::slab_displacement: kind = ContactVar::SlabDisplacement; return true;
    case vr::pad_force: kind = ContactVar::PadForce; return true;
    case vr::initial_force: kind = ContactVar::InitialForce; return true;
    default: break;
  }
  if (r < 1016u || r >= 1000u + 16u * kMaxWheels) return false;
  const std::uint32_t k = (r - 1000u) % 16u;
  if (k > static_cast<std::uint32_t>(ContactVar::WheelOffset)) return false;
  contact = static_cast<int>((r - 1000u) / 16u);
  kind = static_cast<ContactVar>(k);
  return true;
}

const VariableTable& variable_table(int wheels) {
  static std::mutex m;
  static std::unique_ptr<VariableTable> tables[kMaxWheels + 1];
  if (wheels < 1 || wheels > kMaxWheels) wheels = 1;
  std::lock_guard<std::mutex> lock(m);
  if (!tables[wheels]) tables[wheels] = make_table(wheels);
  return *tables[wheels];
}

int VariableTable::find(std::uint32_t ref, Type type) const {
  for (std::size_t i = 0; i < vars.size(); ++i) {
    const bool same = vars[i].type == type || (type == Type::Integer && vars[i].type == Type::Enumeration);
    if (vars[i].vr == ref && same) return static_cast<int>(i);
  }
  return -1;
}

int VariableTable::find(const std::string& name) const {
  for (std::size_t i = 0; i < vars.size(); ++i)
    if (name == vars[i].name) return static_cast<int>(i);
  return -1;
}

const std::vector<Variable>& variables() { return variable_table(1).vars; }
int find_variable(std::uint32_t ref, Type type) { return variable_table(1).find(ref, type); }
int find_variable(const std::string& name) { return variable_table(1).find(name); }

std::string guid(int wheels) {
  char tail[3];
  std::snprintf(tail, sizeof tail, "%02x", wheels);
  std::string g = kGuid;  // "{...2e01}"
  g.replace(g.size() - 3, 2, tail);
  return g;
}

int wheels_from_guid(const char* g) {
  if (!g) return 0;
  const std::string s(g), base(kGuid);
  if (s.size() != base.size() || s.compare(0, base.size() - 3, base, 0, base.size() - 3) != 0 || s.back() != '}') return 0;
  const std::string tail = s.substr(s.size() - 3, 2);
  if (!std::isxdigit(static_cast<unsigned char>(tail[0])) || !std::isxdigit(static_cast<unsigned char>(tail[1]))) return 0;
  const int n = static_cast<int>(std::strtol(tail.c_str(), nullptr, 16));
  return n >= 1 && n <= kMaxWheels && guid(n) == s ? n : 0;
}

}  // namespace slabtrack::fmu
