// A disk cache of moving kernels, keyed by everything the kernel depends on. The file holds the
// complete key text, compared in full on load (a hash only names the file), and a checksum; any
// mismatch or damage is a miss, so a stale or foreign kernel is never returned.
#pragma once
#include <memory>
#include <string>

#include "moving_kernel.hpp"

namespace slabtrack {

/// The cache key: the kernel format version, every track parameter, the speed, the kernel
/// options and the observer offset, written exactly (hexadecimal floating point).
std::string kernel_key(const TrackParams& p, double speed, const KernelOptions& opt, double offset = 0.0);

/// The kernel stored under key in directory dir, or nullptr (missing, damaged or another key).
std::shared_ptr<const MovingKernel> load_kernel(const std::string& dir, const std::string& key);

/// Stores the kernel (written to a temporary file, then renamed). Returns false if the directory
/// cannot be written; the cache is an optimisation, so that is not an error.
bool save_kernel(const std::string& dir, const std::string& key, const MovingKernel& kernel);

/// The file a key maps to within dir.
std::string kernel_file(const std::string& dir, const std::string& key);

}  // namespace slabtrack
