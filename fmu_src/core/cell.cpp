#include "cell.hpp"

#include <algorithm>
#include <cmath>

#include "support.hpp"

namespace slabtrack {

Eigen::Matrix4cd segment_stiffness(const Beam& beam, double l, double w, cd s) {
  const Waves wv = beam.waves(w, s);
  const BeamSection& sec = beam.section();
  Eigen::Matrix4cd C, F;
  for (int j = 0; j < 4; ++j) {
    const int r = j % 2;
    const bool right = j >= 2;                   // referenced to the right end: exp(-i q (l - x))
    const cd k = right ? -wv.q[r] : wv.q[r];     // wavenumber of exp(-i k x)
    const cd a = std::exp(-kI * wv.q[r] * l);
    const cd e0 = right ? a : 1.0, e1 = right ? 1.0 : a;  // values at x = 0 and x = l
    const cd rho = beam.rotation_ratio(k, w);
    cd Q, Mo;  // shear force and bending moment per unit amplitude (see docs/theory.md)
    if (sec.shear) {
      Q = beam.kGA(w) * (-kI * k - rho);
      Mo = beam.EI(w) * (-kI * k) * rho;
    } else {
      Q = -kI * beam.EI(w) * k * k * k;
      Mo = -beam.EI(w) * k * k;
    }
    C(0, j) = e0;
    C(1, j) = rho * e0;
    C(2, j) = e1;
    C(3, j) = rho * e1;
    F(0, j) = -Q * e0;
    F(1, j) = -Mo * e0;
    F(2, j) = Q * e1;
    F(3, j) = Mo * e1;
  }
  // K = F C^-1  <=>  C^T K^T = F^T.
  const Eigen::Matrix4cd Kt = C.transpose().partialPivLu().solve(F.transpose());
  Eigen::Matrix4cd K = Kt.transpose();
  return 0.5 * (K + K.transpose());
}

namespace {

cd wavenumber_from_lambda(cd lambda, double L) {
  // lambda = exp(-i q L)  =>  q = i log(lambda) / L
  return kI * std::log(lambda) / L;
}

}  // namespace

std::vector<cd> cell_bloch_wavenumbers(const TrackParams& p, const Beam& rail, double w) {
  const double L = p.cell_length;
  const auto& a = p.fastener.positions;
  const int N = static_cast<int>(a.size());
  const bool cont = p.support == SupportType::ContinuousSlab;
  // Nodes: 0, the fasteners, L (the right end, shared with the next cell).
  std::vector<double> xs = {0.0};
  std::vector<int> fastener_node(N);
  for (int k = 0; k < N; ++k) {
    if (a[k] > xs.back() + 1e-12) xs.push_back(a[k]);
    fastener_node[k] = static_cast<int>(xs.size()) - 1;
  }
  xs.push_back(L);
  const int nn = static_cast<int>(xs.size());
  const int dpn = cont ? 4 : 2;  // DOFs per node: rail (w, r) [+ slab (w, r)]
  const int ndof = nn * dpn;
  Eigen::MatrixXcd K = Eigen::MatrixXcd::Zero(ndof, ndof);
  const cd kp = spring_stiffness(p.fastener.stiffness, p.fastener.loss_factor, p.fastener.dashpot, w);
  const Beam slab(slab_section(p.slab));
  const cd ks = spring_stiffness(p.layer.stiffness_per_length, p.layer.loss_factor, p.layer.dashpot_per_length, w);
  for (int e = 0; e + 1 < nn; ++e) {
    const double l = xs[e + 1] - xs[e];
    const Eigen::Matrix4cd Kr = segment_stiffness(rail, l, w, 0.0);
    const int idx[4] = {e * dpn, e * dpn + 1, (e + 1) * dpn, (e + 1) * dpn + 1};
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j) K(idx[i], idx[j]) += Kr(i, j);
    if (cont) {
      const Eigen::Matrix4cd Ks = segment_stiffness(slab, l, w, ks);
      const int sdx[4] = {e * dpn + 2, e * dpn + 3, (e + 1) * dpn + 2, (e + 1) * dpn + 3};
      for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j) K(sdx[i], sdx[j]) += Ks(i, j);
    }
  }
  if (cont) {
    for (int k = 0; k < N; ++k) {
      const int rw = fastener_node[k] * dpn, sw = rw + 2;
      K(rw, rw) += kp;
      K(sw, sw) += kp;
      K(rw, sw) -= kp;
      K(sw, rw) -= kp;
    }
  } else {
    // Pads in series with the support receptance: K_eff = (I/k_p + H)^-1 on the rail w DOFs.
    const auto sup = make_support(p)->at(w);
    Eigen::MatrixXcd H;
    sup->fastener_matrix(0.0, H);
    H.diagonal().array() += 1.0 / kp;
    const Eigen::MatrixXcd Keff = H.inverse();
    for (int k = 0; k < N; ++k)
      for (int l = 0; l < N; ++l) K(fastener_node[k] * dpn, fastener_node[l] * dpn) += Keff(k, l);
  }
  // Condense the interior nodes onto [left, right].
  const int nb = dpn;
  std::vector<int> bnd, inr;
  for (int i = 0; i < nb; ++i) bnd.push_back(i);
  for (int i = 0; i < nb; ++i) bnd.push_back((nn - 1) * dpn + i);
  for (int i = nb; i < (nn - 1) * dpn; ++i) inr.push_back(i);
  const int ni = static_cast<int>(inr.size());
  Eigen::MatrixXcd Kbb(2 * nb, 2 * nb), Kbi(2 * nb, ni), Kii(ni, ni);
  for (int i = 0; i < 2 * nb; ++i) {
    for (int j = 0; j < 2 * nb; ++j) Kbb(i, j) = K(bnd[i], bnd[j]);
    for (int j = 0; j < ni; ++j) Kbi(i, j) = K(bnd[i], inr[j]);
  }
  for (int i = 0; i < ni; ++i)
    for (int j = 0; j < ni; ++j) Kii(i, j) = K(inr[i], inr[j]);
  Eigen::MatrixXcd Kc = Kbb;
  if (ni > 0) Kc -= Kbi * Kii.partialPivLu().solve(Kbi.transpose());
  const Eigen::MatrixXcd KLL = Kc.topLeftCorner(nb, nb), KLR = Kc.topRightCorner(nb, nb);
  const Eigen::MatrixXcd KRL = Kc.bottomLeftCorner(nb, nb), KRR = Kc.bottomRightCorner(nb, nb);
  const Eigen::MatrixXcd Q = KLL + KRR;
  std::vector<cd> lambdas;
  if (nb == 2) {
    // Palindromic reduction with mu = lambda + 1/lambda (K_RL = K_LR^T, Q symmetric):
    // mu^2 det P + mu (P11 Q22 + Q11 P22 - (P12 + P21) Q12) + det Q - (P12 - P21)^2 = 0.
    const Eigen::MatrixXcd& P = KLR;
    const cd Qo = 0.5 * (Q(0, 1) + Q(1, 0));
    const cd c2 = P(0, 0) * P(1, 1) - P(0, 1) * P(1, 0);
    const cd c1 = P(0, 0) * Q(1, 1) + Q(0, 0) * P(1, 1) - (P(0, 1) + P(1, 0)) * Qo;
    const cd c0 = Q(0, 0) * Q(1, 1) - Qo * Qo - (P(0, 1) - P(1, 0)) * (P(0, 1) - P(1, 0));
    const cd disc = std::sqrt(c1 * c1 - 4.0 * c2 * c0);
    const cd t = (std::real(std::conj(c1) * disc) >= 0.0) ? -0.5 * (c1 + disc) : -0.5 * (c1 - disc);
    for (cd mu : {t / c2, c0 / t}) {
      const cd sq = std::sqrt(mu * mu - 4.0);
      const cd big = (std::abs(mu + sq) >= std::abs(mu - sq)) ? 0.5 * (mu + sq) : 0.5 * (mu - sq);
      lambdas.push_back(1.0 / big);  // the root with |lambda| <= 1
    }
  } else {
    // General linearization: [d; lambda d], standard eigenproblem with K_LR^-1.
    Eigen::MatrixXcd A = Eigen::MatrixXcd::Zero(2 * nb, 2 * nb);
    const Eigen::PartialPivLU<Eigen::MatrixXcd> lu(KLR);
    A.topRightCorner(nb, nb) = Eigen::MatrixXcd::Identity(nb, nb);
    A.bottomLeftCorner(nb, nb) = -lu.solve(KRL);
    A.bottomRightCorner(nb, nb) = -lu.solve(Q);
    const Eigen::VectorXcd ev = Eigen::ComplexEigenSolver<Eigen::MatrixXcd>(A, false).eigenvalues();
    std::vector<cd> all(ev.data(), ev.data() + ev.size());
    std::sort(all.begin(), all.end(), [](cd x, cd y) { return std::abs(x) < std::abs(y); });
    for (int i = 0; i < nb; ++i) lambdas.push_back(all[i]);
  }
  std::vector<cd> q;
  for (cd lam : lambdas) q.push_back(wavenumber_from_lambda(lam, L));
  std::sort(q.begin(), q.end(), [](cd x, cd y) { return x.imag() > y.imag(); });  // least attenuated first
  return q;
}

}  // namespace slabtrack
