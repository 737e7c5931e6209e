#include "kernel_cache.hpp"

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>
#include <thread>
#include <vector>

#include <unistd.h>

namespace slabtrack {

namespace {

constexpr char kMagic[8] = {'S', 'L', 'A', 'B', 'K', 'E', 'R', 'N'};
constexpr std::uint32_t kFormat = 2;  // the file layout (2: the observer offset)
#ifndef SLABTRACK_KERNEL_SOURCE_HASH
#error "SLABTRACK_KERNEL_SOURCE_HASH (a hash of the core sources, from CMake) is required"
#endif
constexpr const char* kSourceHash = SLABTRACK_KERNEL_SOURCE_HASH;  // the code that built the kernel

std::uint64_t fnv1a(const void* data, std::size_t n, std::uint64_t h = 1469598103934665603ull) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}

void add(std::ostringstream& s, const char* name, double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%a", x);
  s << name << '=' << buf << '\n';
}

template <class T>
void write(std::vector<char>& b, const T* x, std::size_t n) {
  const char* p = reinterpret_cast<const char*>(x);
  b.insert(b.end(), p, p + n * sizeof(T));
}

template <class T>
bool read(const std::vector<char>& b, std::size_t& at, T* x, std::size_t n) {
  if (at + n * sizeof(T) > b.size()) return false;
  std::memcpy(x, b.data() + at, n * sizeof(T));
  at += n * sizeof(T);
  return true;
}

}  // namespace

std::string kernel_key(const TrackParams& p, double speed, const KernelOptions& o, double offset) {
  std::ostringstream s;
  s << "slabtrack-kernel-format=" << kFormat << "\nsource=" << kSourceHash << '\n';
  add(s, "rail.E", p.rail.E);
  add(s, "rail.G", p.rail.G);
  add(s, "rail.rho", p.rail.rho);
  add(s, "rail.A", p.rail.A);
  add(s, "rail.I", p.rail.I);
  add(s, "rail.kappa", p.rail.kappa);
  add(s, "rail.loss_factor", p.rail.loss_factor);
  add(s, "rail.retardation_time", p.rail.retardation_time);
  s << "rail.timoshenko=" << p.rail.timoshenko << '\n';
  add(s, "fastener.stiffness", p.fastener.stiffness);
  add(s, "fastener.loss_factor", p.fastener.loss_factor);
  add(s, "fastener.dashpot", p.fastener.dashpot);
  for (double a : p.fastener.positions) add(s, "fastener.position", a);
  s << "support=" << static_cast<int>(p.support) << '\n';
  add(s, "cell_length", p.cell_length);
  add(s, "slab.length", p.slab.length);
  add(s, "slab.E", p.slab.E);
  add(s, "slab.rho", p.slab.rho);
  add(s, "slab.width_half", p.slab.width_half);
  add(s, "slab.thickness", p.slab.thickness);
  add(s, "slab.loss_factor", p.slab.loss_factor);
  add(s, "slab.retardation_time", p.slab.retardation_time);
  add(s, "layer.stiffness_per_length", p.layer.stiffness_per_length);
  add(s, "layer.loss_factor", p.layer.loss_factor);
  add(s, "layer.dashpot_per_length", p.layer.dashpot_per_length);
  add(s, "sleeper.mass", p.sleeper.mass);
  add(s, "sleeper.ballast_stiffness", p.sleeper.ballast_stiffness);
  add(s, "sleeper.ballast_loss_factor", p.sleeper.ballast_loss_factor);
  add(s, "sleeper.ballast_dashpot", p.sleeper.ballast_dashpot);
  add(s, "speed", speed);
  add(s, "kernel.dt", o.dt);
  add(s, "kernel.length", o.length);
  s << "kernel.phases=" << o.phases << "\nkernel.n_harmonics=" << o.n_harmonics << '\n';
  add(s, "kernel.f_max", o.f_max);
  add(s, "kernel.taper", o.taper);
  add(s, "kernel.thin_above", o.thin_above);
  s << "kernel.oversampling=" << o.oversampling << "\nkernel.fit_samples=" << o.fit_samples << '\n';
  const MovingOptions& q = o.quadrature;
  add(s, "q.db", q.db);
  add(s, "q.db_scale", q.db_scale);
  add(s, "q.db_max", q.db_max);
  add(s, "q.b_fine", q.b_fine);
  add(s, "q.b_fine_floor", q.b_fine_floor);
  s << "q.octaves=" << q.octaves << '\n';
  add(s, "q.octave_growth", q.octave_growth);
  s << "q.tail_correction=" << q.tail_correction << '\n';
  add(s, "offset", offset);
  return s.str();
}

std::string kernel_file(const std::string& dir, const std::string& key) {
  char name[64];
  std::snprintf(name, sizeof name, "kernel-%016llx.bin", static_cast<unsigned long long>(fnv1a(key.data(), key.size())));
  return dir + "/" + name;
}

std::shared_ptr<const MovingKernel> load_kernel(const std::string& dir, const std::string& key) {
  std::ifstream in(kernel_file(dir, key), std::ios::binary);
  if (!in) return nullptr;
  std::vector<char> b((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (b.size() < 8 + sizeof(std::uint64_t) || std::memcmp(b.data(), kMagic, 8) != 0) return nullptr;
  std::uint64_t sum;
  std::memcpy(&sum, b.data() + b.size() - sizeof sum, sizeof sum);
  if (fnv1a(b.data(), b.size() - sizeof sum) != sum) return nullptr;
  std::size_t at = 8;
  std::uint64_t klen = 0;
  if (!read(b, at, &klen, 1) || klen != key.size() || at + klen > b.size()) return nullptr;
  if (std::memcmp(b.data() + at, key.data(), klen) != 0) return nullptr;
  at += klen;
  double dt, L, phi0, offset;
  std::int32_t P, lags;
  if (!read(b, at, &dt, 1) || !read(b, at, &L, 1) || !read(b, at, &phi0, 1) || !read(b, at, &offset, 1) || !read(b, at, &P, 1) ||
      !read(b, at, &lags, 1))
    return nullptr;
  if (P < 1 || lags < 1 || static_cast<std::size_t>(P) * lags > (b.size() / sizeof(double))) return nullptr;
  std::vector<std::int32_t> seat32(P);
  std::vector<double> data(static_cast<std::size_t>(kKernelOutputs) * P * lags);
  std::int32_t nf = 0;
  if (!read(b, at, seat32.data(), seat32.size()) || !read(b, at, data.data(), data.size()) || !read(b, at, &nf, 1)) return nullptr;
  if (nf < 1 || nf > 100000) return nullptr;
  std::vector<double> fasteners(nf);
  if (!read(b, at, fasteners.data(), fasteners.size())) return nullptr;
  if (at + sizeof sum != b.size()) return nullptr;
  try {
    return std::make_shared<MovingKernel>(dt, L, phi0, P, lags, std::move(data), std::vector<int>(seat32.begin(), seat32.end()),
                                          std::move(fasteners), offset);
  } catch (const std::exception&) {
    return nullptr;
  }
}

bool save_kernel(const std::string& dir, const std::string& key, const MovingKernel& k) {
  std::vector<char> b;
  write(b, kMagic, 8);
  const std::uint64_t klen = key.size();
  write(b, &klen, 1);
  write(b, key.data(), key.size());
  const double dt = k.dt(), L = k.cell_length(), phi0 = k.phase_origin(), offset = k.offset();
  const std::int32_t P = k.phases(), lags = k.lags();
  write(b, &dt, 1);
  write(b, &L, 1);
  write(b, &phi0, 1);
  write(b, &offset, 1);
  write(b, &P, 1);
  write(b, &lags, 1);
  const std::vector<std::int32_t> seat32(k.seats().begin(), k.seats().end());
  write(b, seat32.data(), seat32.size());
  write(b, k.data().data(), k.data().size());
  const std::int32_t nf = static_cast<std::int32_t>(k.fasteners().size());
  write(b, &nf, 1);
  write(b, k.fasteners().data(), k.fasteners().size());
  const std::uint64_t sum = fnv1a(b.data(), b.size());
  write(b, &sum, 1);
  const std::string file = kernel_file(dir, key);
  // Unique per process and thread: instances in several threads may store the same kernel at once.
  const std::string tmp = file + ".tmp" + std::to_string(static_cast<long>(::getpid())) + "-" +
                          std::to_string(std::hash<std::thread::id>{}(std::this_thread::get_id()));
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return false;
    out.write(b.data(), static_cast<std::streamsize>(b.size()));
    if (!out) {
      std::remove(tmp.c_str());
      return false;
    }
  }
  if (std::rename(tmp.c_str(), file.c_str()) != 0) {
    std::remove(tmp.c_str());
    return false;
  }
  return true;
}

}  // namespace slabtrack
