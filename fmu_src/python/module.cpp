// nanobind module slabtrack._core over the numerical core. It converts arrays and dictionaries at
// the edge and translates the core's exceptions; nothing else happens here.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <memory>
#include <string>
#include <vector>

#include "track.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using slabtrack::cd;

namespace {

using InArray = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

std::vector<double> to_vector(const InArray& a) { return std::vector<double>(a.data(), a.data() + a.shape(0)); }

template <class T>
nb::ndarray<nb::numpy, T> new_array(std::initializer_list<size_t> shape) {
  size_t n = 1;
  for (size_t s : shape) n *= s;
  T* data = new T[n > 0 ? n : 1]();
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<T*>(p); });
  return nb::ndarray<nb::numpy, T>(data, shape, owner);
}

double get_double(const nb::dict& d, const char* key) {
  if (!d.contains(key)) throw slabtrack::ParameterError(key, "missing from the parameter set");
  nb::handle h = d[key];
  if (nb::isinstance<nb::bool_>(h)) throw slabtrack::ParameterError(key, "a number, got a bool");
  try {
    return nb::cast<double>(h);
  } catch (const nb::cast_error&) {
    throw slabtrack::ParameterError(key, "a number");
  }
}

std::string get_string(const nb::dict& d, const char* key) {
  if (!d.contains(key)) throw slabtrack::ParameterError(key, "missing from the parameter set");
  try {
    return nb::cast<std::string>(d[key]);
  } catch (const nb::cast_error&) {
    throw slabtrack::ParameterError(key, "a string");
  }
}

slabtrack::TrackParams params_from_dict(const nb::dict& d) {
  slabtrack::TrackParams p;
  p.rail.E = get_double(d, "rail.E");
  p.rail.G = get_double(d, "rail.G");
  p.rail.rho = get_double(d, "rail.rho");
  p.rail.A = get_double(d, "rail.A");
  p.rail.I = get_double(d, "rail.I");
  p.rail.kappa = get_double(d, "rail.kappa");
  p.rail.loss_factor = get_double(d, "rail.loss_factor");
  const std::string model = get_string(d, "rail.model");
  if (model == "timoshenko") p.rail.timoshenko = true;
  else if (model == "euler") p.rail.timoshenko = false;
  else throw slabtrack::ParameterError("rail.model", "\"timoshenko\" or \"euler\", got \"" + model + "\"");
  p.fastener.stiffness = get_double(d, "fastener.stiffness");
  p.fastener.loss_factor = get_double(d, "fastener.loss_factor");
  p.fastener.dashpot = get_double(d, "fastener.dashpot");
  if (!d.contains("fastener.positions")) throw slabtrack::ParameterError("fastener.positions", "missing from the parameter set");
  try {
    p.fastener.positions = nb::cast<std::vector<double>>(d["fastener.positions"]);
  } catch (const nb::cast_error&) {
    throw slabtrack::ParameterError("fastener.positions", "a list of numbers");
  }
  const std::string type = get_string(d, "support.type");
  if (type == "separate_slabs") p.support = slabtrack::SupportType::SeparateSlabs;
  else if (type == "continuous_slab") p.support = slabtrack::SupportType::ContinuousSlab;
  else if (type == "sleepers") p.support = slabtrack::SupportType::Sleepers;
  else throw slabtrack::ParameterError("support.type", "one of separate_slabs, continuous_slab, sleepers, got \"" + type + "\"");
  p.cell_length = get_double(d, "cell_length");
  p.slab.length = get_double(d, "slab.length");
  p.slab.E = get_double(d, "slab.E");
  p.slab.rho = get_double(d, "slab.rho");
  p.slab.width_half = get_double(d, "slab.width_half");
  p.slab.thickness = get_double(d, "slab.thickness");
  p.slab.loss_factor = get_double(d, "slab.loss_factor");
  p.layer.stiffness_per_length = get_double(d, "support.stiffness_per_length");
  p.layer.loss_factor = get_double(d, "support.loss_factor");
  p.layer.dashpot_per_length = get_double(d, "support.dashpot_per_length");
  p.sleeper.mass = get_double(d, "sleeper.mass");
  p.sleeper.ballast_stiffness = get_double(d, "sleeper.ballast_stiffness");
  p.sleeper.ballast_loss_factor = get_double(d, "sleeper.ballast_loss_factor");
  p.sleeper.ballast_dashpot = get_double(d, "sleeper.ballast_dashpot");
  return p;
}

class PyTrack {
 public:
  explicit PyTrack(const nb::dict& d) : model_(std::make_unique<slabtrack::TrackModel>(params_from_dict(d))) {}
  explicit PyTrack(const slabtrack::TrackParams& p) : model_(std::make_unique<slabtrack::TrackModel>(p)) {}

  /// The causal stand-in the FMU integrates: loss factors as Kelvin-Voigt dashpots matched at f_ref.
  PyTrack kelvin_voigt(double f_ref) const { return PyTrack(slabtrack::kelvin_voigt_equivalent(model_->params(), f_ref)); }

  nb::ndarray<nb::numpy, cd> receptance(double x_load, const InArray& x_resp, const InArray& freqs, bool slab,
                                        double rel_tol) const {
    const std::vector<double> xs = to_vector(x_resp), fs = to_vector(freqs);
    auto out = new_array<cd>({fs.size(), xs.size()});
    cd* o = out.data();
    slabtrack::StationaryOptions opt;
    opt.rel_tol = rel_tol;
    {
      nb::gil_scoped_release release;
      for (size_t i = 0; i < fs.size(); ++i) {
        const auto r = slab ? model_->stationary(fs[i], x_load, {}, xs, opt) : model_->stationary(fs[i], x_load, xs, {}, opt);
        const Eigen::VectorXcd& v = slab ? r.slab : r.rail;
        for (size_t j = 0; j < xs.size(); ++j) o[i * xs.size() + j] = v(j);
      }
    }
    return out;
  }

  nb::tuple moving_load(double speed, double freq, const InArray& positions, int n_harmonics, double db,
                        double b_fine, int octaves, double growth, bool tail_correction, double offset) const {
    const std::vector<double> ps = to_vector(positions);
    slabtrack::MovingOptions opt;
    opt.tail_correction = tail_correction;
    opt.db = db;
    opt.b_fine = b_fine;
    opt.octaves = octaves;
    opt.octave_growth = growth;
    slabtrack::MovingResult r;
    {
      nb::gil_scoped_release release;
      r = offset == 0.0 ? model_->moving(speed, freq, ps, n_harmonics, opt)
                        : model_->moving_offsets(speed, freq, ps, {offset}, n_harmonics, opt).front();
    }
    if (r.slab.size() == 0) r.slab = Eigen::VectorXcd::Constant(static_cast<Eigen::Index>(ps.size()), cd(NAN, NAN));
    auto rail = new_array<cd>({ps.size()}), slab = new_array<cd>({ps.size()}), pad = new_array<cd>({ps.size()}),
         seat = new_array<cd>({ps.size()});
    auto harm = new_array<cd>({static_cast<size_t>(r.harmonics.size())});
    for (size_t i = 0; i < ps.size(); ++i) {
      rail.data()[i] = r.rail(i);
      slab.data()[i] = r.slab(i);
      pad.data()[i] = r.pad(i);
      seat.data()[i] = r.slab_seat(i);
    }
    for (Eigen::Index i = 0; i < r.harmonics.size(); ++i) harm.data()[i] = r.harmonics(i);
    return nb::make_tuple(rail, slab, harm, pad, seat);
  }

  // The moving load observed at several offsets in one pass: (rail, harmonics, pad, seat), each with a
  // leading axis over the offsets.
  nb::tuple moving_offsets(double speed, double freq, const InArray& positions, const InArray& offsets, int n_harmonics) const {
    const std::vector<double> ps = to_vector(positions), xs = to_vector(offsets);
    std::vector<slabtrack::MovingResult> r;
    {
      nb::gil_scoped_release release;
      r = model_->moving_offsets(speed, freq, ps, xs, n_harmonics);
    }
    const size_t nq = xs.size(), np_ = ps.size(), nh = static_cast<size_t>(2 * n_harmonics + 1);
    auto rail = new_array<cd>({nq, np_}), pad = new_array<cd>({nq, np_}), seat = new_array<cd>({nq, np_});
    auto harm = new_array<cd>({nq, nh});
    for (size_t q = 0; q < nq; ++q) {
      for (size_t i = 0; i < np_; ++i) {
        rail.data()[q * np_ + i] = r[q].rail(i);
        pad.data()[q * np_ + i] = r[q].pad(i);
        seat.data()[q * np_ + i] = r[q].slab_seat(i);
      }
      for (size_t n = 0; n < nh; ++n) harm.data()[q * nh + n] = r[q].harmonics(n);
    }
    return nb::make_tuple(rail, harm, pad, seat);
  }

  nb::tuple moving_spectrum(double speed, double freq, int n_harmonics, double db, double b_fine, int octaves) const {
    slabtrack::MovingOptions opt;
    opt.db = db;
    opt.b_fine = b_fine;
    opt.octaves = octaves;
    slabtrack::MovingSpectrum s;
    {
      nb::gil_scoped_release release;
      s = model_->moving_spectrum(speed, freq, n_harmonics, opt);
    }
    const size_t nb_ = static_cast<size_t>(s.b.size()), nh = static_cast<size_t>(s.rail.cols());
    auto b = new_array<double>({nb_}), w = new_array<double>({nb_}), om = new_array<double>({nb_});
    auto rail = new_array<cd>({nb_, nh}), slab = new_array<cd>({nb_, nh});
    for (size_t j = 0; j < nb_; ++j) {
      b.data()[j] = s.b(j);
      w.data()[j] = s.weight(j);
      om.data()[j] = s.omega(j);
      for (size_t n = 0; n < nh; ++n) {
        rail.data()[j * nh + n] = s.rail(j, n);
        slab.data()[j * nh + n] = s.slab(j, n);
      }
    }
    return nb::make_tuple(b, w, om, rail, slab);
  }

  nb::ndarray<nb::numpy, cd> dispersion(const InArray& freqs) const {
    const std::vector<double> fs = to_vector(freqs);
    std::vector<std::vector<cd>> all(fs.size());
    {
      nb::gil_scoped_release release;
      for (size_t i = 0; i < fs.size(); ++i) all[i] = model_->bloch_wavenumbers(fs[i]);
    }
    const size_t nw = fs.empty() ? 0 : all[0].size();
    auto out = new_array<cd>({fs.size(), nw});
    for (size_t i = 0; i < fs.size(); ++i)
      for (size_t j = 0; j < nw; ++j) out.data()[i * nw + j] = all[i][j];
    return out;
  }

  nb::ndarray<nb::numpy, double> decay_rate(const InArray& bands, double x_ref, const std::string& which,
                                            int points_per_band) const {
    if (which != "rail" && which != "slab") throw slabtrack::ParameterError("which", "\"rail\" or \"slab\", got \"" + which + "\"");
    const std::vector<double> bs = to_vector(bands);
    std::vector<double> dr;
    {
      nb::gil_scoped_release release;
      dr = model_->decay_rate(bs, x_ref, which == "slab", points_per_band);
    }
    auto out = new_array<double>({dr.size()});
    for (size_t i = 0; i < dr.size(); ++i) out.data()[i] = dr[i];
    return out;
  }

  double cell_length() const { return model_->cell_length(); }
  double critical_speed() const { return model_->critical_speed(); }
  nb::ndarray<nb::numpy, double> fastener_positions() const {
    const auto& a = model_->fasteners();
    auto out = new_array<double>({a.size()});
    for (size_t i = 0; i < a.size(); ++i) out.data()[i] = a[i];
    return out;
  }

 private:
  std::unique_ptr<slabtrack::TrackModel> model_;
};

}  // namespace

NB_MODULE(_core, m) {
  m.doc() = "Numerical core of slabtrack (C++/Eigen): the infinite periodic slab track. SI units, frequencies in Hz.";
  nb::exception<slabtrack::ParameterError>(m, "ParameterError", PyExc_ValueError);
  nb::exception<slabtrack::NumericalError>(m, "NumericalError", PyExc_ArithmeticError);

  nb::class_<PyTrack>(m, "TrackModel")
      .def(nb::init<const nb::dict&>(), "params"_a,
           "Build the track from a flat dict of dotted keys (all keys required; see slabtrack.params).")
      .def("kelvin_voigt", &PyTrack::kelvin_voigt, "f_ref"_a,
           "The same track with every loss factor replaced by a Kelvin-Voigt dashpot of equal loss at f_ref [Hz] "
           "(the causal stand-in of the FMU).")
      .def_prop_ro("cell_length", &PyTrack::cell_length, "period of the track [m]")
      .def_prop_ro("fastener_positions", &PyTrack::fastener_positions, nb::rv_policy::move, "fastener positions within the cell [m]")
      .def("critical_speed", &PyTrack::critical_speed, "lowest critical speed of the smeared track [m/s]")
      .def(
          "rail_receptance",
          [](const PyTrack& t, double x_load, const InArray& x, const InArray& f, double tol) { return t.receptance(x_load, x, f, false, tol); },
          "x_load"_a, "x_resp"_a, "freqs"_a, "rel_tol"_a = 1e-9,
          "Rail displacement [m/N] at x_resp (n_freq, n_x) for a unit force on the rail at x_load; freqs in Hz.")
      .def(
          "slab_receptance",
          [](const PyTrack& t, double x_load, const InArray& x, const InArray& f, double tol) { return t.receptance(x_load, x, f, true, tol); },
          "x_load"_a, "x_resp"_a, "freqs"_a, "rel_tol"_a = 1e-9,
          "Support (slab) displacement [m/N] at track positions x_resp for a unit force on the rail at x_load.")
      .def("moving_load", &PyTrack::moving_load, "speed"_a, "freq"_a, "positions"_a, "n_harmonics"_a, "db"_a = 0.0,
           "b_fine"_a = 0.0, "octaves"_a = 4, "octave_growth"_a = 2.0, "tail_correction"_a = true,
           "offset"_a = 0.0,
           "(rail, slab, harmonics, pad, seat): envelopes [m/N] at load positions in a cell (observed at load + offset), rail "
           "harmonics A_n, n=-H..H, nearest-fastener force [N/N] and support displacement there; slab is NaN for offset != 0.")
      .def("moving_offsets", &PyTrack::moving_offsets, "speed"_a, "freq"_a, "positions"_a, "offsets"_a, "n_harmonics"_a,
           "(rail, harmonics, pad, seat) of the moving load observed at each offset [m] from it, one pass")
      .def("moving_spectrum", &PyTrack::moving_spectrum, "speed"_a, "freq"_a, "n_harmonics"_a, "db"_a = 0.0,
           "b_fine"_a = 0.0, "octaves"_a = 4,
           "(b, weight, omega, U, S): fixed-frame content of rail (U) and support (S); u = (1/2pi) sum_j weight_j sum_n U[j,n] exp(i(k_n x + omega_j t)).")
      .def("dispersion", &PyTrack::dispersion, "freqs"_a,
           "Bloch wavenumbers q [rad/m] (n_freq, n_waves) of waves exp(i(w t - q x)) decaying in +x (Im q <= 0).")
      .def("decay_rate", &PyTrack::decay_rate, "band_centres"_a, "x_ref"_a, "which"_a = "rail", "points_per_band"_a = 9,
           "EN 15461 decay rate [dB/m] per one-third-octave band.");
}
