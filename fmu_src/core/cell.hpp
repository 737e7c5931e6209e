// Free (Bloch) waves of one periodic cell, from the exact dynamic stiffness of the cell.
// The rail (and a continuous slab) between nodes are exact spectral beam elements; the fasteners
// and what stands under them enter as the condensed stiffness (I/k_p + H)^-1 on the rail nodes.
// Condensing to the two cell-end nodes and imposing d_right = lambda d_left gives the quadratic
// eigenproblem (lambda^2 K_LR + lambda (K_LL + K_RR) + K_RL) d = 0; lambda = exp(-i q L).
#pragma once
#include <Eigen/Dense>
#include <vector>

#include "beam.hpp"
#include "params.hpp"

namespace slabtrack {

/// Exact dynamic stiffness [N/m, N, N m] of a uniform beam segment of length l [m] at w [rad/s] on
/// foundation s [N/m^2]: nodal forces (F0, M0, F1, M1) = K (w0, r0, w1, r1), r = rotation (psi for
/// Timoshenko, w' for Euler). Built from the four free waves, each referenced to the end it decays
/// from, so it stays well conditioned for long segments.
Eigen::Matrix4cd segment_stiffness(const Beam& beam, double l, double w, cd s);

/// The Bloch wavenumbers q [rad/m] (exp(i(w t - q x)), Im q <= 0, Re q in [-pi/L, pi/L)) of the
/// track at w [rad/s], sorted by attenuation.
std::vector<cd> cell_bloch_wavenumbers(const TrackParams& p, const Beam& rail, double w);

}  // namespace slabtrack
