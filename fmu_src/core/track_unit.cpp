#include "track_unit.hpp"

#include <cmath>
#include <cstring>
#include <sstream>

namespace slabtrack {

namespace {

std::uint64_t fnv1a(const void* data, std::size_t n, std::uint64_t h = 1469598103934665603ull) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}

// The state checksum: FNV-1a over 64-bit words (the state is mostly doubles), then a final mix;
// about 8 times faster than the byte-wise hash, which matters because an implicit co-simulation
// gets and sets the state at every step.
std::uint64_t word_sum(const std::uint8_t* p, std::size_t n) {
  std::uint64_t h = 1469598103934665603ull;
  std::size_t i = 0;
  for (; i + 8 <= n; i += 8) {
    std::uint64_t w;
    std::memcpy(&w, p + i, 8);
    h = (h ^ w) * 1099511628211ull;
  }
  for (; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  h ^= h >> 31;
  h *= 0x9e3779b97f4a7c15ull;
  return h ^ (h >> 29);
}

std::string num(double x) {
  std::ostringstream s;
  s.precision(12);
  s << x;
  return s.str();
}

void require_finite_input(const char* name, double x, const char* unit) {
  if (!std::isfinite(x)) throw InputError(std::string(name) + ": expected a finite value in " + unit + ", got " + num(x));
}

constexpr char kMagic[8] = {'S', 'L', 'A', 'B', 'U', 'N', 'I', 'T'};
constexpr std::uint32_t kStateVersion = 3;  // 2: word-wise checksum; 3: several contacts

template <class T>
void put(std::vector<std::uint8_t>& b, const T& x) {
  const auto* p = reinterpret_cast<const std::uint8_t*>(&x);
  b.insert(b.end(), p, p + sizeof(T));
}

template <class T>
T get(const std::vector<std::uint8_t>& b, std::size_t& at) {
  if (at + sizeof(T) > b.size()) throw InputError("FMU state: truncated (expected more bytes)");
  T x;
  std::memcpy(&x, b.data() + at, sizeof(T));
  at += sizeof(T);
  return x;
}

}  // namespace

std::vector<double> pair_offsets(const std::vector<double>& w, std::vector<int>& pair) {
  const int N = static_cast<int>(w.size());
  if (N < 1 || N > 64) throw ParameterError("wheels", "1 to 64 contacts", static_cast<double>(N));
  if (w[0] != 0.0) throw ParameterError("wheel_offset[1]", "0 (offsets are measured from the first contact)", w[0]);
  for (int i = 0; i < N; ++i) {
    if (!std::isfinite(w[i]) || std::abs(w[i]) > 1e4)
      throw ParameterError("wheel_offset[" + std::to_string(i + 1) + "]", "a finite offset within 10 km", w[i]);
    for (int j = 0; j < i; ++j)
      if (std::abs(w[i] - w[j]) < 1e-3)
        throw ParameterError("wheel_offset[" + std::to_string(i + 1) + "]",
                             "contacts at least 1 mm apart (contact " + std::to_string(j + 1) + " is at " + num(w[j]) + " m)", w[i]);
  }
  constexpr double kSame = 1e-9;  // [m]
  std::vector<double> out;
  pair.assign(static_cast<std::size_t>(N) * N, -1);
  for (int i = 0; i < N; ++i)
    for (int j = 0; j < N; ++j) {
      const double d = i == j ? 0.0 : w[i] - w[j];
      int found = -1;
      for (std::size_t q = 0; q < out.size(); ++q)
        if (std::abs(out[q] - d) <= kSame) found = static_cast<int>(q);
      if (found < 0) {
        found = static_cast<int>(out.size());
        out.push_back(d);
      }
      pair[i * N + j] = found;
    }
  return out;
}

namespace {
ContactKernels single(std::shared_ptr<const MovingKernel> k) {
  ContactKernels c;
  c.wheel_offsets = {0.0};
  c.kernels = {std::move(k)};
  c.pair = {0};
  return c;
}
}  // namespace

TrackUnit::TrackUnit(std::shared_ptr<const MovingKernel> kernel, double speed, double position_tolerance)
    : TrackUnit(single(std::move(kernel)), speed, position_tolerance) {}

TrackUnit::TrackUnit(ContactKernels contacts, double speed, double position_tolerance)
    : C_(std::move(contacts)), v_(speed), tol_(position_tolerance) {
  if (!(std::isfinite(speed) && speed >= 0.0)) throw ParameterError("speed", "a finite speed >= 0 m/s", speed);
  require_range("position_tolerance", position_tolerance, 0.0, 1e3, "m");
  N_ = static_cast<int>(C_.wheel_offsets.size());
  std::vector<int> pair;
  const std::vector<double> offsets = pair_offsets(C_.wheel_offsets, pair);
  if (C_.kernels.empty() || C_.pair.size() != pair.size())
    throw NumericalError("track unit: expected one kernel per contact offset and an N x N pair table");
  const MovingKernel& k0 = *C_.kernels.front();
  for (int i = 0; i < N_; ++i)
    for (int j = 0; j < N_; ++j) {
      const int q = C_.pair[i * N_ + j];
      if (q < 0 || q >= static_cast<int>(C_.kernels.size()) || !C_.kernels[q])
        throw NumericalError("track unit: bad kernel index in the pair table");
      const MovingKernel& k = *C_.kernels[q];
      if (std::abs(k.offset() - (i == j ? 0.0 : C_.wheel_offsets[i] - C_.wheel_offsets[j])) > 1e-9)
        throw NumericalError("track unit: the kernel of contacts " + std::to_string(i + 1) + " <- " + std::to_string(j + 1) +
                             " is for offset " + num(k.offset()) + " m");
      if (k.dt() != k0.dt() || k.lags() != k0.lags() || k.cell_length() != k0.cell_length() || k.phases() != k0.phases())
        throw NumericalError("track unit: the kernels differ in time step, length or cell");
    }
  off_ = C_.wheel_offsets;
  dt_ = k0.dt();
  n_ = k0.lags();
  fingerprint_ = 1469598103934665603ull;
  for (const auto& k : C_.kernels) {
    fingerprint_ = fnv1a(k->data().data(), k->data().size() * sizeof(double), fingerprint_);
    const double xi = k->offset();
    fingerprint_ = fnv1a(&xi, sizeof xi, fingerprint_);
  }
  fingerprint_ = fnv1a(C_.pair.data(), C_.pair.size() * sizeof(int), fingerprint_);
  fingerprint_ = fnv1a(off_.data(), off_.size() * sizeof(double), fingerprint_);
  fingerprint_ = fnv1a(&v_, sizeof v_, fingerprint_);
  fingerprint_ = fnv1a(&dt_, sizeof dt_, fingerprint_);
  F_.assign(N_, 0.0);
  dF_.assign(N_, 0.0);
  ring_.assign(static_cast<std::size_t>(N_) * 2 * n_, 0.0);
  if (N_ > 1) {
    ringf_.assign(ring_.size(), 0.0f);
    kf_.resize(C_.kernels.size());
    for (int i = 0; i < N_; ++i)
      for (int j = 0; j < N_; ++j) {
        const int q = C_.pair[i * N_ + j];
        if (i != j && kf_[q].empty()) kf_[q].assign(C_.kernels[q]->data().begin(), C_.kernels[q]->data().end());
      }
  }
  start(0.0);
}

void TrackUnit::fill_float_rings() {
  if (N_ > 1) std::copy(ring_.begin(), ring_.end(), ringf_.begin());
}

double TrackUnit::pair_convolve(KernelOutput o, int i, int j, const MovingKernel::Phase& ph, int first, int n) const {
  const int q = C_.pair[i * N_ + j];
  if (i == j) return C_.kernels[q]->convolve_from(o, ph, first, history(j), n);
  return C_.kernels[q]->convolve_from(o, ph, first, history_f(j), n, kf_[q].data());
}

void TrackUnit::check_contact(int i, const char* what) const {
  if (i < 0 || i >= N_)
    throw InputError(std::string(what) + ": expected a contact index in [0, " + std::to_string(N_ - 1) + "], got " + std::to_string(i));
}

void TrackUnit::start(double t0, double preload) { start(t0, std::vector<double>(N_, preload)); }

void TrackUnit::start(double t0, const std::vector<double>& preload) {
  require_finite_input("start time", t0, "s");
  if (static_cast<int>(preload.size()) != N_)
    throw InputError("initial_force: expected " + std::to_string(N_) + " values, got " + std::to_string(preload.size()));
  bool any = false;
  for (double p : preload) {
    require_finite_input("initial_force", p, "N");
    any = any || p != 0.0;
  }
  t0_ = t_ = t0;
  k_next_ = 0;
  // A preload is a full history of that force (the kernel's memory is n_ lags).
  committed_ = any ? n_ : 0;
  head_ = 0;
  std::fill(dF_.begin(), dF_.end(), 0.0);
  dx_ = 0.0;
  dx_given_ = false;
  x_last_ = x_;
  for (int j = 0; j < N_; ++j)
    std::fill(ring_.begin() + static_cast<std::ptrdiff_t>(j) * 2 * n_, ring_.begin() + static_cast<std::ptrdiff_t>(j + 1) * 2 * n_,
              preload[j]);
  fill_float_rings();
}

void TrackUnit::set_force(int contact, double F) {
  check_contact(contact, "contact_force");
  require_finite_input(N_ == 1 ? "contact_force" : ("contact_force[" + std::to_string(contact + 1) + "]").c_str(), F, "N");
  F_[contact] = F;
}

void TrackUnit::set_position(double x) {
  require_finite_input("contact_position", x, "m");
  if (k_next_ > 0) {
    // Once running, the position continues the previous one at the speed (or its derivative).
    const double expected = x_;
    if (std::abs(x - expected) > tol_) {
      throw InputError("contact_position: expected " + num(expected) + " m (the previous position advanced at " +
                       num(dx_given_ ? dx_ : v_) + " m/s) within position_tolerance = " + num(tol_) + " m, got " +
                       num(x) + " m (a jump of " + num(x - expected) + " m)");
    }
    if (v_ > 0.0 && x < x_last_ - tol_)
      throw InputError("contact_position: expected a position >= " + num(x_last_) +
                       " m (the contact moves forward), got " + num(x) + " m");
  }
  x_ = x;
}

void TrackUnit::set_force_derivative(int contact, double dF) {
  check_contact(contact, "der(contact_force)");
  require_finite_input("der(contact_force)", dF, "N/s");
  dF_[contact] = dF;
}

void TrackUnit::set_position_derivative(double dx) {
  require_finite_input("der(contact_position)", dx, "m/s");
  dx_ = dx;
  dx_given_ = true;
}

void TrackUnit::set_position_tolerance(double tol) {
  if (!(std::isfinite(tol) && tol >= 0.0 && tol <= 1e3))
    throw InputError("position_tolerance: expected a finite value in [0, 1000] m, got " + num(tol));
  tol_ = tol;
}

void TrackUnit::push_all(double tau) {
  head_ = head_ == 0 ? n_ - 1 : head_ - 1;
  for (int j = 0; j < N_; ++j) {
    double* r = ring_.data() + static_cast<std::size_t>(j) * 2 * n_;
    const double F = F_[j] + dF_[j] * tau;
    r[head_] = F;
    r[head_ + n_] = F;
    if (N_ > 1) {
      float* rf = ringf_.data() + static_cast<std::size_t>(j) * 2 * n_;
      rf[head_] = rf[head_ + n_] = static_cast<float>(F);
    }
  }
  if (committed_ < n_) ++committed_;
}

void TrackUnit::step(double current_time, double h) {
  if (!std::isfinite(current_time) || std::abs(current_time - t_) > 1e-9 * std::max(1.0, std::abs(t_)) + tolerance_time())
    throw InputError("doStep: expected currentCommunicationPoint = " + num(t_) + " s (the end of the previous step), got " +
                     num(current_time) + " s");
  if (!(std::isfinite(h) && h > 0.0))
    throw InputError("doStep: expected a communication step size > 0 s, got " + num(h) + " s");
  const double t_end = t_ + h;
  const double xdot = dx_given_ ? dx_ : v_;
  // Commit the samples in [t, t + h).
  for (;;) {
    const double tk = grid_time(k_next_);
    if (tk >= t_end - tolerance_time()) break;
    const double tau = tk - t_;
    push_all(tau);
    x_last_ = x_ + xdot * tau;
    ++k_next_;
  }
  // The inputs at the new time, extrapolated; the derivatives apply to one step only.
  for (int j = 0; j < N_; ++j) {
    F_[j] += dF_[j] * h;
    dF_[j] = 0.0;
  }
  x_ += xdot * h;
  dx_ = 0.0;
  dx_given_ = false;
  const double on_grid = grid_time(k_next_);
  t_ = std::abs(t_end - on_grid) <= tolerance_time() ? on_grid : t_end;
}

void TrackUnit::open_sample(double& alpha, double& tau, double& xo) const {
  const double tk = grid_time(k_next_);
  tau = tk - t_;  // >= 0 up to rounding
  if (committed_ == 0 || tau <= tolerance_time()) {
    alpha = 1.0;
    tau = 0.0;
    xo = x_;
    return;
  }
  alpha = 1.0 - tau / dt_;
  xo = x_ + (dx_given_ ? dx_ : v_) * tau;
}

void TrackUnit::evaluate(int i, double x_shift, int o_first, int o_last, double* y) const {
  if (i < 0 || i >= N_) throw InputError("output: expected a contact index in [0, " + std::to_string(N_ - 1) + "], got " + std::to_string(i));
  // Outputs o_first..o_last under contact i at the current time: the open sample (forces
  // F_j + dF_j tau at the position xo, shifted by x_shift) blended with the newest committed one,
  // one phase look-up per source: sum_j [c_0^ij F_j(open) + sum_{l >= 1} c_l^ij F_j(k - l)].
  double alpha, tau, xo;
  open_sample(alpha, tau, xo);
  const int past = static_cast<int>(std::min<std::int64_t>(committed_, n_ - 1));
  for (int o = o_first; o <= o_last; ++o) y[o - o_first] = 0.0;
  for (int j = 0; j < N_; ++j) {
    const MovingKernel& K = kernel(i, j);
    const MovingKernel::Phase ph = K.phase(xo + x_shift + off_[j]);
    const double Fj = F_[j] + dF_[j] * tau;
    MovingKernel::Phase pc;
    if (alpha < 1.0) pc = K.phase(x_last_ + off_[j]);
    for (int o = o_first; o <= o_last; ++o) {
      const auto ko = static_cast<KernelOutput>(o);
      double open = K.feedthrough(ko, ph) * Fj;
      if (past > 0) open += pair_convolve(ko, i, j, ph, 1, past);
      y[o - o_first] +=
          alpha >= 1.0 ? open : alpha * open + (1.0 - alpha) * pair_convolve(ko, i, j, pc, 0, static_cast<int>(committed_));
    }
  }
}

double TrackUnit::value(KernelOutput o, int i, double x_shift) const {
  double y;
  evaluate(i, x_shift, static_cast<int>(o), static_cast<int>(o), &y);
  return y;
}

double TrackUnit::position_derivative(KernelOutput o, int i) const {
  const double h = 0.25 * C_.kernels.front()->cell_length() / C_.kernels.front()->phases();
  return (value(o, i, h) - value(o, i, -h)) / (2.0 * h);
}

double TrackUnit::phase() const { return locate(x_, C_.kernels.front()->cell_length()).s; }

UnitOutputs TrackUnit::outputs(int i) const {
  double y[kKernelOutputs];
  evaluate(i, 0.0, 0, kKernelOutputs - 1, y);
  UnitOutputs u;
  u.rail_displacement = y[0];
  u.rail_velocity = y[1];
  u.slab_displacement = y[2];
  u.pad_force = y[3];
  u.phase = locate(x_ + off_[i], C_.kernels.front()->cell_length()).s;
  return u;
}

double TrackUnit::feedthrough(KernelOutput o, int i, int j) const {
  check_contact(i, "feedthrough");
  check_contact(j, "feedthrough");
  double alpha, tau, xo;
  open_sample(alpha, tau, xo);
  const MovingKernel& K = kernel(i, j);
  return alpha * K.feedthrough(o, K.phase(xo + off_[j]));
}

std::vector<std::uint8_t> TrackUnit::serialize() const {
  std::vector<std::uint8_t> b;
  serialize(b);
  return b;
}

void TrackUnit::serialize(std::vector<std::uint8_t>& b) const {
  b.assign(kMagic, kMagic + 8);
  b.reserve(128 + 16 * N_ + sizeof(double) * n_ * N_);
  put(b, kStateVersion);
  put(b, fingerprint_);
  put(b, static_cast<std::int32_t>(n_));
  put(b, static_cast<std::int32_t>(N_));
  put(b, t0_);
  put(b, t_);
  put(b, k_next_);
  for (int j = 0; j < N_; ++j) {
    put(b, F_[j]);
    put(b, dF_[j]);
  }
  put(b, x_);
  put(b, dx_);
  put(b, static_cast<std::uint8_t>(dx_given_));
  put(b, x_last_);
  put(b, tol_);
  put(b, committed_);
  // The histories newest first (no buffer offsets): each is contiguous in its mirrored buffer.
  for (int j = 0; j < N_; ++j) {
    const auto* hist = reinterpret_cast<const std::uint8_t*>(history(j));
    b.insert(b.end(), hist, hist + sizeof(double) * static_cast<std::size_t>(n_));
  }
  const std::uint64_t sum = word_sum(b.data(), b.size());
  put(b, sum);
}

void TrackUnit::restore(const std::vector<std::uint8_t>& b) {
  if (b.size() < 8 + sizeof(std::uint64_t) || std::memcmp(b.data(), kMagic, 8) != 0)
    throw InputError("FMU state: expected a SlabTrack unit state, got " + std::to_string(b.size()) + " bytes of something else");
  std::uint64_t stored_sum;
  std::memcpy(&stored_sum, b.data() + b.size() - sizeof stored_sum, sizeof stored_sum);
  if (word_sum(b.data(), b.size() - sizeof stored_sum) != stored_sum) throw InputError("FMU state: checksum mismatch (corrupted state)");
  std::size_t at = 8;
  const auto version = get<std::uint32_t>(b, at);
  if (version != kStateVersion)
    throw InputError("FMU state: expected state format version " + std::to_string(kStateVersion) + ", got " + std::to_string(version));
  const auto fp = get<std::uint64_t>(b, at);
  if (fp != fingerprint_)
    throw InputError("FMU state: it belongs to a unit with other parameters (kernel fingerprint differs)");
  const auto n = get<std::int32_t>(b, at);
  if (n != n_) throw InputError("FMU state: expected " + std::to_string(n_) + " history samples, got " + std::to_string(n));
  const auto nc = get<std::int32_t>(b, at);
  if (nc != N_) throw InputError("FMU state: expected " + std::to_string(N_) + " contacts, got " + std::to_string(nc));
  const double t0 = get<double>(b, at), t = get<double>(b, at);
  const auto k_next = get<std::int64_t>(b, at);
  std::vector<double> F(N_), dF(N_);
  for (int j = 0; j < N_; ++j) {
    F[j] = get<double>(b, at);
    dF[j] = get<double>(b, at);
  }
  const double x = get<double>(b, at), dx = get<double>(b, at);
  const bool dx_given = get<std::uint8_t>(b, at) != 0;
  const double x_last = get<double>(b, at), tol = get<double>(b, at);
  const auto committed = get<std::int64_t>(b, at);
  const std::size_t hist_bytes = sizeof(double) * static_cast<std::size_t>(n_);
  if (at + N_ * hist_bytes + sizeof stored_sum != b.size())
    throw InputError("FMU state: expected " + std::to_string(at + N_ * hist_bytes + sizeof stored_sum) + " bytes, got " +
                     std::to_string(b.size()));
  if (committed < 0 || committed > n_ || k_next < 0)
    throw InputError("FMU state: inconsistent history counters");
  // All checked: commit.
  t0_ = t0;
  t_ = t;
  k_next_ = k_next;
  F_ = std::move(F);
  dF_ = std::move(dF);
  x_ = x;
  dx_ = dx;
  dx_given_ = dx_given;
  x_last_ = x_last;
  tol_ = tol;
  committed_ = committed;
  head_ = 0;
  for (int j = 0; j < N_; ++j) {
    double* r = ring_.data() + static_cast<std::size_t>(j) * 2 * n_;
    std::memcpy(r, b.data() + at + j * hist_bytes, hist_bytes);
    std::memcpy(r + n_, b.data() + at + j * hist_bytes, hist_bytes);
  }
  fill_float_rings();
}

}  // namespace slabtrack
