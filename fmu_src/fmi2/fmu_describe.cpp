// fmu_describe TEMPLATE OUT VERSION [WHEELS]: writes modelDescription.xml from the template in
// modelDescription/ and the binary's variable table (variables.cpp, describe.cpp), so that the
// two agree. WHEELS (default 1) is the number of contacts.
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

#include "variables.hpp"

using namespace slabtrack::fmu;

int main(int argc, char** argv) {
  if (argc != 4 && argc != 5) {
    std::cerr << "usage: fmu_describe TEMPLATE OUT VERSION [WHEELS]\n";
    return 2;
  }
  const int wheels = argc == 5 ? std::atoi(argv[4]) : 1;
  if (wheels < 1 || wheels > kMaxWheels) {
    std::cerr << "fmu_describe: WHEELS must be 1.." << kMaxWheels << "\n";
    return 2;
  }
  std::ifstream in(argv[1]);
  if (!in) {
    std::cerr << "fmu_describe: cannot read " << argv[1] << "\n";
    return 1;
  }
  std::stringstream buf;
  buf << in.rdbuf();
  std::string xml = buf.str();
  auto replace = [&](const std::string& key, const std::string& value) {
    const auto at = xml.find(key);
    if (at == std::string::npos) {
      std::cerr << "fmu_describe: the template has no " << key << "\n";
      std::exit(1);
    }
    xml.replace(at, key.size(), value);
  };
  replace("@GUID@", guid(wheels));
  replace("@VERSION@", argv[3]);
  replace("@MODEL_VARIABLES@", model_variables_xml(wheels));
  replace("@MODEL_STRUCTURE@", model_structure_xml(wheels));
  std::ofstream out(argv[2]);
  out << xml;
  return out ? 0 : 1;
}
