// The FMU's variables: one table, from which the binary serves values and fmu_describe writes the
// <ModelVariables> and <ModelStructure> of modelDescription.xml, so the two cannot drift apart.
#pragma once
#include <cstdint>
#include <deque>
#include <string>
#include <vector>

namespace slabtrack::fmu {

enum class Type { Real, Integer, Boolean, Enumeration };
enum class Causality { Parameter, CalculatedParameter, Input, Output };
enum class Variability { Fixed, Tunable, Continuous };

struct Variable {
  std::uint32_t vr;
  const char* name;
  Type type;
  Causality causality;
  Variability variability;
  const char* unit;         // Real: the unit name declared in <UnitDefinitions>; "" for none
  const char* declared;     // Enumeration: the type name; "" otherwise
  double start;             // default start value (Integer/Boolean/Enumeration as numbers)
  double min, max;          // range checked on set (NaN: none)
  const char* description;
};

/// The most contacts one FMU can have.
constexpr int kMaxWheels = 64;

/// The variables of an FMU with `wheels` contacts, in modelDescription order (index i + 1 in
/// <ModelStructure>). One contact: contact_force, rail_displacement, ...; several: contact_force[i],
/// rail_displacement[i], ... (i = 1..wheels), and wheel_offset[i] for i >= 2.
struct VariableTable {
  int wheels = 1;
  std::vector<Variable> vars;
  std::deque<std::string> text;  // storage of the generated names and descriptions
  /// Index for a value reference of the given type, or -1.
  int find(std::uint32_t vr, Type type) const;
  /// Index for a name, or -1.
  int find(const std::string& name) const;
};
/// The table for 1..kMaxWheels contacts, built once.
const VariableTable& variable_table(int wheels);

/// The single-contact table (variable_table(1).vars) and its look-ups.
const std::vector<Variable>& variables();
int find_variable(std::uint32_t vr, Type type);
int find_variable(const std::string& name);

/// The per-contact variables. Contact 0 keeps the value references of the single-contact FMU;
/// contact i >= 1 has 1000 + 16 i + kind.
enum class ContactVar : int { Force = 0, RailDisplacement, RailVelocity, SlabDisplacement, PadForce, InitialForce, WheelOffset };
std::uint32_t contact_vr(ContactVar kind, int contact);
/// Which per-contact variable a value reference is; false if none.
bool decode_contact_vr(std::uint32_t vr, ContactVar& kind, int& contact);

/// The GUID of the FMU with `wheels` contacts: the single-contact GUID with the contact count in
/// its last two hex digits (the variable set differs with the count, so the GUID does too).
std::string guid(int wheels);
/// The contact count a GUID of this model stands for, or 0 if it is not one of ours.
int wheels_from_guid(const char* guid);

/// <ModelVariables> and <ModelStructure> elements for `wheels` contacts (written into
/// modelDescription.xml by fmu_describe and by `slabtrack fmu --wheels`).
std::string model_variables_xml(int wheels);
std::string model_structure_xml(int wheels);

// Value references used by the implementation.
namespace vr {
constexpr std::uint32_t contact_force = 1, contact_position = 2;
constexpr std::uint32_t rail_displacement = 10, rail_velocity = 11, slab_displacement = 12, pad_force = 13, phase = 14;
constexpr std::uint32_t cell_length = 20;
constexpr std::uint32_t initial_force = 209, wheels = 210;
}  // namespace vr

/// The single-contact model's GUID (also written into modelDescription.xml).
extern const char* const kGuid;
extern const char* const kModelIdentifier;

}  // namespace slabtrack::fmu
