// The poses' error, from frame-to-frame disagreement beyond the sensor's own noise.
//
// A pixel of frame i moved into frame j lands off j's surface by the point-to-plane distance
// r = e_z g = n . (w x p + t) for a relative pose error (w, t) of the pair (in camera j). Per pair,
// (w, t) by weighted least squares over its pixels (weights 1 / the noise's variance,
// (sigma(z_i)^2 + interp_w sigma(z_j)^2) g^2), re-associated in three rounds, with its covariance
// from the residuals. Over pairs 1, 2, 4, ... frames apart (up to the turnover, where pairs still
// share half their view), |w|^2 and |t|^2 less the estimate's own variance are one draw each of the
// relative error's variance, which white error gives the same at every gap (2 sigma^2 per axis), a
// walk in proportion to the gap, a timing error in proportion to the frames' speeds and turn rates,
// and an error in proportion to the motion with the turn (and move) between the frames: a forward
// selection over those parts, then what a frame meets in its map (estimatePoseError).
#include <tbb/parallel_for.h>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <limits>
#include <cstdio>
#include <cstdlib>
#include <map>

#include "calib/calibration.hpp"

namespace mabdi {
namespace {

// The frames' median spacing in time (s; 1/30 when it cannot be told).
double frameSpacing(const FramePairs& fp) {
  std::vector<double> d;
  const auto& f = *fp.frames;
  for (std::size_t i = 1; i < f.size(); ++i)
    if (f[i].index - f[i - 1].index == 1) d.push_back(f[i].timestamp_s - f[i - 1].timestamp_s);
  if (d.empty()) return 1.0 / 30.0;
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2), d.end());
  return d[d.size() / 2] > 0 ? d[d.size() / 2] : 1.0 / 30.0;
}

using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

// One pair's relative pose error: d = w x p + t moves j's points off their surfaces by n . d, so
// r = e_z g = [(p x n)^T n^T] [w; t] plus noise: weighted least squares (weights 1 / the noise's
// variance), twice re-weighted to drop residuals past 3 robust sigmas. `H` the normal matrix
// (scaled by the residuals' robust variance: H^-1 is the estimate's covariance from noise).
bool pairError(const std::vector<detail::PairSample>& v, const NoiseEstimate& noise, Vec6& delta, Mat6& H, std::size_t& used) {
  struct Row {
    Vec6 J;
    double r, w;
  };
  std::vector<Row> rows;
  for (const auto& x : v) {
    if (x.g < 0.4f) continue;  // grazing (past about 65 degrees): the normal is unreliable
    const Vec3d p(x.p_m[0], x.p_m[1], x.p_m[2]), n(x.n[0], x.n[1], x.n[2]);
    const double si = noise.valid() ? noise.at(x.z_i_m) : 0.0, sj = noise.valid() ? noise.at(x.z_j_m) : 0.0;
    const double nv = (si * si + x.interp_w * sj * sj) * x.g * x.g + 2.5e-7;  // + (0.5 mm)^2: no weight unbounded
    Row r;
    r.J << p.cross(n), n;
    r.r = static_cast<double>(x.e_z_m) * x.g;
    r.w = 1.0 / nv;
    rows.push_back(r);
  }
  if (rows.size() < 100) return false;
  std::vector<char> keep(rows.size(), 1);
  delta.setZero();
  for (int it = 0; it < 3; ++it) {
    Mat6 A = Mat6::Zero();
    Vec6 b = Vec6::Zero();
    for (std::size_t k = 0; k < rows.size(); ++k)
      if (keep[k]) A += rows[k].w * rows[k].J * rows[k].J.transpose(), b += rows[k].w * rows[k].J * rows[k].r;
    // A little damping: a direction the scene does not fix (a plane's slide) stays at zero.
    const double damp = 1e-9 * A.trace();
    delta = (A + damp * Mat6::Identity()).ldlt().solve(b);
    std::vector<double> z;
    for (std::size_t k = 0; k < rows.size(); ++k) z.push_back((rows[k].r - rows[k].J.dot(delta)) * std::sqrt(rows[k].w));
    const double sig = std::max(1e-9, detail::robustSigma(z));
    used = 0;
    for (std::size_t k = 0; k < rows.size(); ++k) {
      keep[k] = std::abs(z[k]) <= 3 * sig;
      used += keep[k];
    }
    // The estimate's covariance from the residuals themselves (the sandwich A^-1 B A^-1, B = sum
    // w^2 r^2 J J^T over the kept rows): right even where the noise model is not; H is its inverse.
    Mat6 A2 = Mat6::Zero(), B = Mat6::Zero();
    for (std::size_t k = 0; k < rows.size(); ++k)
      if (keep[k]) {
        const double res = rows[k].r - rows[k].J.dot(delta);
        A2 += rows[k].w * rows[k].J * rows[k].J.transpose();
        B += rows[k].w * rows[k].w * res * res * rows[k].J * rows[k].J.transpose();
      }
    const Eigen::SelfAdjointEigenSolver<Mat6> es(A2);
    if (es.eigenvalues().minCoeff() > 1e-6 * es.eigenvalues().maxCoeff()) {
      const Mat6 Ai = A2.inverse();
      H = (Ai * B * Ai).inverse();
      H = 0.5 * (H + H.transpose());
    } else {
      H = A2;  // directions the scene does not fix: the information as the weights give it
    }
  }
  return true;
}

// Non-negative least squares of y = a x1 + b x2 (two features, no intercept).
void fit2(const std::vector<double>& x1, const std::vector<double>& x2, const std::vector<double>& y, double& a, double& b) {
  double s11 = 0, s12 = 0, s22 = 0, t1 = 0, t2 = 0;
  for (std::size_t i = 0; i < y.size(); ++i) s11 += x1[i] * x1[i], s12 += x1[i] * x2[i], s22 += x2[i] * x2[i], t1 += x1[i] * y[i], t2 += x2[i] * y[i];
  a = b = 0;
  const double det = s11 * s22 - s12 * s12;
  if (det > 1e-12 * s11 * s22) {
    a = (s22 * t1 - s12 * t2) / det;
    b = (s11 * t2 - s12 * t1) / det;
  }
  if (a < 0 || b < 0 || !(det > 1e-12 * s11 * s22)) {
    const double a_only = s11 > 0 ? std::max(0.0, t1 / s11) : 0.0, b_only = s22 > 0 ? std::max(0.0, t2 / s22) : 0.0;
    double ea = 0, eb = 0;
    for (std::size_t i = 0; i < y.size(); ++i) ea += std::pow(a_only * x1[i] - y[i], 2), eb += std::pow(b_only * x2[i] - y[i], 2);
    if (ea < eb) a = a_only, b = 0;
    else a = 0, b = b_only;
  }
}

// One pair measured: its relative error (delta, with H the inverse of its covariance from noise),
// the motion between its frames, and the share of i's pixels found in j (its overlap).
struct PairMeasure {
  int gap = 0;
  Vec6 delta = Vec6::Zero();
  Mat6 H = Mat6::Zero();
  std::size_t used = 0;
  double overlap = 0, turn_rad = 0, move_m = 0;
  double rates_turn2 = 0, rates_speed2 = 0;  // |omega_i|^2 + |omega_j|^2 (rad^2/s^2), |v_i|^2 + |v_j|^2 (m^2/s^2)
  bool ok = false, full = false;
};

// The camera's speed and turn rate at time t, over +-1/60 s of the track.
void ratesAt(const std::vector<StampedPose>& track, double t, double max_gap_s, double& speed, double& turn) {
  speed = turn = 0;
  constexpr double h = 1.0 / 60.0;
  Isometry3d a, b;
  if (!interpolatePose(track, t - h, max_gap_s, a) || !interpolatePose(track, t + h, max_gap_s, b)) return;
  speed = (b.translation() - a.translation()).norm() / (2 * h);
  turn = Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle() / (2 * h);
}

std::vector<PairMeasure> measurePairs(const FramePairs& fp, const NoiseEstimate& noise, double offset_s, int gap, int max_pairs,
                                      const CalibrationParams& p) {
  const auto& f = *fp.frames;
  std::vector<std::pair<int, int>> all;
  for (std::size_t a = 0; a < f.size(); ++a)
    for (std::size_t b = a + 1; b < f.size() && f[b].index - f[a].index <= gap; ++b)
      if (f[b].index - f[a].index == gap) all.emplace_back(static_cast<int>(a), static_cast<int>(b));
  std::vector<std::pair<int, int>> pairs;
  for (int i = 0; i < max_pairs && i < static_cast<int>(all.size()); ++i)
    pairs.push_back(all[all.size() <= static_cast<std::size_t>(max_pairs) ? static_cast<std::size_t>(i)
                                                                          : static_cast<std::size_t>(i) * all.size() / static_cast<std::size_t>(max_pairs)]);
  std::vector<PairMeasure> out(pairs.size());
  tbb::parallel_for(std::size_t(0), pairs.size(), [&](std::size_t k) {
    const auto [a, b] = pairs[k];
    PairMeasure& m = out[k];
    m.gap = gap;
    Isometry3d Ta, Tb;
    if (!interpolatePose(*fp.track, f[static_cast<std::size_t>(a)].timestamp_s + offset_s, p.max_pose_gap_s, Ta) ||
        !interpolatePose(*fp.track, f[static_cast<std::size_t>(b)].timestamp_s + offset_s, p.max_pose_gap_s, Tb))
      return;
    const Isometry3d rel = Ta.inverse() * Tb;
    m.turn_rad = Eigen::AngleAxisd(rel.linear()).angle();
    m.move_m = rel.translation().norm();
    for (int fr : {a, b}) {
      double v = 0, w = 0;
      ratesAt(*fp.track, f[static_cast<std::size_t>(fr)].timestamp_s + offset_s, p.max_pose_gap_s, v, w);
      m.rates_speed2 += v * v;
      m.rates_turn2 += w * w;
    }
    const DepthImage& di = f[static_cast<std::size_t>(a)].depth;
    std::size_t valid = 0;
    for (int v = p.pair_stride_px / 2; v < di.height_px; v += p.pair_stride_px)
      for (int u = p.pair_stride_px / 2; u < di.width_px; u += p.pair_stride_px) valid += isValidDepth(di.at(u, v));
    // Three rounds: each moves frame j's pose by the error found and finds j's pixels again (the
    // first round's association is only right to first order in the error); the errors add up.
    for (int round = 0; round < 3; ++round) {
      std::vector<detail::PairSample> v;
      detail::pairSamples(di, Ta, f[static_cast<std::size_t>(b)].depth, Tb, fp.K, p.pair_stride_px, true, v, 0.2, &noise);
      if (round == 0) m.overlap = valid ? static_cast<double>(v.size()) / static_cast<double>(valid) : 0.0;
      Vec6 d;
      if (!pairError(v, noise, d, m.H, m.used)) return;
      m.delta += d;
      // The points sit at d = w x q + t off their surfaces: q <- q - d, i.e. T_j <- T_j C^-1 with
      // C = [R(-w) | -t].
      Isometry3d C = Isometry3d::Identity();
      const Vec3d w = d.head<3>();
      if (w.norm() > 0) C.linear() = Eigen::AngleAxisd(-w.norm(), w.normalized()).toRotationMatrix();
      C.translation() = -d.tail<3>();
      Tb = Tb * C.inverse();
    }
    const Eigen::SelfAdjointEigenSolver<Mat6> es(m.H);
    m.full = es.eigenvalues().minCoeff() > 1e-6 * es.eigenvalues().maxCoeff();
    m.ok = true;
  });
  return out;
}

// A scene that leaves directions free (a plane's slides and spin): every well-fixed direction e of
// a pair (an eigenvector of H) measures (e . delta)^2 - 1/lambda = |e_r|^2 var_r + |e_t|^2 var_t,
// fitted over all such directions (per axis, relative).
void fitFreeDirections(const std::vector<PairMeasure>& ms, double& var_r, double& var_t) {
  std::vector<double> x1, x2, y;
  for (const auto& m : ms) {
    if (!m.ok) continue;
    const Eigen::SelfAdjointEigenSolver<Mat6> es(m.H);
    const double lmax = es.eigenvalues().maxCoeff();
    for (int c = 0; c < 6; ++c) {
      const double l = es.eigenvalues()(c);
      if (!(l > 1e-4 * lmax)) continue;  // a direction the scene hardly fixes
      const Vec6 e = es.eigenvectors().col(c);
      const double proj = e.dot(m.delta);
      x1.push_back(e.head<3>().squaredNorm());
      x2.push_back(e.tail<3>().squaredNorm());
      y.push_back(proj * proj - 1.0 / l);
    }
  }
  fit2(x1, x2, y, var_r, var_t);
}

// Non-negative least squares of y = X c (columns of X the features), by dropping the most negative
// coefficient until none is left (at most three features).
std::vector<double> nnls(const std::vector<std::vector<double>>& X, const std::vector<double>& y) {
  const std::size_t nf = X.size();
  std::vector<char> active(nf, 1);
  std::vector<double> c(nf, 0.0);
  for (std::size_t round = 0; round < nf; ++round) {
    std::vector<std::size_t> idx;
    for (std::size_t j = 0; j < nf; ++j)
      if (active[j]) idx.push_back(j);
    if (idx.empty()) break;
    Eigen::MatrixXd A(static_cast<Eigen::Index>(y.size()), static_cast<Eigen::Index>(idx.size()));
    Eigen::VectorXd b(static_cast<Eigen::Index>(y.size()));
    for (std::size_t i = 0; i < y.size(); ++i) {
      b(static_cast<Eigen::Index>(i)) = y[i];
      for (std::size_t k = 0; k < idx.size(); ++k) A(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(k)) = X[idx[k]][i];
    }
    const Eigen::VectorXd sol = A.colPivHouseholderQr().solve(b);
    std::fill(c.begin(), c.end(), 0.0);
    std::size_t worst = nf;
    double worst_v = 0;
    for (std::size_t k = 0; k < idx.size(); ++k) {
      c[idx[k]] = sol(static_cast<Eigen::Index>(k));
      if (c[idx[k]] < worst_v) worst_v = c[idx[k]], worst = idx[k];
    }
    if (worst == nf) return c;
    active[worst] = 0;
  }
  for (double& v : c) v = std::max(0.0, v);
  return c;
}

// Forward selection over the features after the first (white, always in): a feature joins when
// it lowers the fit's weighted squared error by at least a tenth; the coefficients of those chosen
// by NNLS. A pair's squared error is one draw of a chi-square, whose spread grows with its mean:
// weights 1 / (the mean of its gap)^2 make every gap count alike, and a feature must explain a
// trend over the gaps, not a draw.
std::vector<double> selectAndFit(std::vector<std::vector<double>> X, std::vector<double> y, const std::vector<double>& w) {
  // Weighted: each row scaled by sqrt(w).
  for (std::size_t i = 0; i < y.size(); ++i) {
    const double r = std::sqrt(w[i]);
    y[i] *= r;
    for (auto& col : X) col[i] *= r;
  }
  auto sse = [&](const std::vector<std::size_t>& set, std::vector<double>* coef) {
    std::vector<std::vector<double>> sub;
    for (std::size_t j : set) sub.push_back(X[j]);
    const std::vector<double> c = nnls(sub, y);
    double e = 0;
    for (std::size_t i = 0; i < y.size(); ++i) {
      double f = 0;
      for (std::size_t k = 0; k < set.size(); ++k) f += c[k] * sub[k][i];
      e += (f - y[i]) * (f - y[i]);
    }
    if (coef) {
      coef->assign(X.size(), 0.0);
      for (std::size_t k = 0; k < set.size(); ++k) (*coef)[set[k]] = c[k];
    }
    return e;
  };
  std::vector<std::size_t> chosen = {0};
  double best = sse(chosen, nullptr);
  for (;;) {
    // The candidates' errors; of those within 5% of the best, the first in order (the order is
    // the preference: walk, timing, then motion in proportion), as collinear features (a camera at
    // an even speed moves in proportion to the gap) fit alike.
    std::vector<double> err(X.size(), std::numeric_limits<double>::max());
    double least = best;
    for (std::size_t j = 1; j < X.size(); ++j) {
      if (std::find(chosen.begin(), chosen.end(), j) != chosen.end()) continue;
      std::vector<std::size_t> trial = chosen;
      trial.push_back(j);
      err[j] = sse(trial, nullptr);
      least = std::min(least, err[j]);
    }
    std::size_t pick = X.size();
    double pick_e = best;
    for (std::size_t j = 1; j < X.size(); ++j)
      if (err[j] <= 1.05 * least && err[j] < best) {
        pick = j, pick_e = err[j];
        break;
      }
    if (pick == X.size() || least > 0.9 * best) break;
    chosen.push_back(pick);
    best = pick_e;
  }
  std::vector<double> coef;
  sse(chosen, &coef);
  return coef;
}

}  // namespace

namespace {

// Pairs 1, 2, 4, ... 32 frames apart, up to the turnover gap: the last whose median overlap is at
// least a half (the map a frame meets was built by the frames that share its view). Returns it (0:
// no pair), with the pairs measured and each gap's overlap in e.gaps.
int turnoverPairs(const FramePairs& fp, const NoiseEstimate& noise, double offset_s, const CalibrationParams& p,
                  std::vector<PairMeasure>& all, PoseErrorEstimate& e) {
  int turnover = 0;
  for (int gap = 1; gap <= 32; gap *= 2) {
    std::vector<PairMeasure> ms = measurePairs(fp, noise, offset_s, gap, gap == 1 ? 80 : 40, p);
    std::vector<double> ov;
    for (const auto& m : ms)
      if (m.ok) ov.push_back(m.overlap);
    if (ov.empty() || (gap > 1 && ov.size() < 5)) break;
    std::nth_element(ov.begin(), ov.begin() + static_cast<std::ptrdiff_t>(ov.size() / 2), ov.end());
    e.gaps.push_back({gap, ov[ov.size() / 2], static_cast<int>(ov.size())});
    if (ov[ov.size() / 2] < 0.5 && gap > 1) break;
    turnover = gap;
    all.insert(all.end(), ms.begin(), ms.end());
  }
  return turnover;
}

// Per pair, |delta_r|^2 - tr(H^-1)_rr (the three axes' relative variance) against its parts: white
// (two frames' own: 6 a), a walk (the gap's steps: 3 s g), a timing error of tau per frame
// (|omega_i|^2 + |omega_j|^2) tau^2, and an error in proportion to the turn between the frames
// (b |turn|^2: a scale's, a rolling shutter's); the translation (part 1) likewise with the speeds
// and the move, and a lever (a turn that moves the camera's centre: c |turn|^2). Weights 1 / (the
// mean of the pair's gap)^2. Returns the coefficients (per feature).
std::vector<double> fitParts(const std::vector<PairMeasure>& all, int part) {
  std::vector<std::vector<double>> X(part == 0 ? 4 : 5);
  std::vector<double> y;
  std::vector<int> row_gap;
  for (const auto& m : all) {
    if (!m.ok || !m.full) continue;
    const Mat6 C = m.H.inverse();
    y.push_back(part == 0 ? m.delta.head<3>().squaredNorm() - C.topLeftCorner<3, 3>().trace()
                          : m.delta.tail<3>().squaredNorm() - C.bottomRightCorner<3, 3>().trace());
    X[0].push_back(6.0);
    X[1].push_back(3.0 * m.gap);
    X[2].push_back(part == 0 ? m.rates_turn2 : m.rates_speed2);
    X[3].push_back(part == 0 ? m.turn_rad * m.turn_rad : m.move_m * m.move_m);
    if (part == 1) X[4].push_back(m.turn_rad * m.turn_rad);
    row_gap.push_back(m.gap);
  }
  std::map<int, std::pair<double, int>> gap_mean;
  for (std::size_t i = 0; i < y.size(); ++i) gap_mean[row_gap[i]].first += y[i], gap_mean[row_gap[i]].second += 1;
  std::vector<double> w(y.size());
  for (std::size_t i = 0; i < y.size(); ++i) {
    const auto& gm = gap_mean[row_gap[i]];
    const double mean = std::max(gm.first / gm.second, 1e-14);
    w[i] = 1.0 / (mean * mean);
  }
  return selectAndFit(X, y, w);
}

// What a frame meets in its map: frames up to the turnover apart, which share its view. Per frame:
// the white error, and half of what the walk's steps and the motion give over the turnover's time
// T (the move and the turn at the median speed and turn rate: the map a frame sees was built by
// frames within the turnover of it, whatever its own rate). A timing error stays a time (the sigma
// model's TIME_MS, which each frame multiplies by its own speed and turn rate: the error of its own
// instant).
void mapError(const std::vector<PairMeasure>& all, int turnover, double T, PoseErrorEstimate& e) {
  std::vector<double> turns, speeds;
  for (const auto& m : all)
    if (m.ok) turns.push_back(std::sqrt(m.rates_turn2 / 2)), speeds.push_back(std::sqrt(m.rates_speed2 / 2));
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  const double turn_T = median(turns) * T, move_T = median(speeds) * T;
  e.map_t_m = std::sqrt(e.t_m * e.t_m + (e.walk_t_m * e.walk_t_m * turnover + std::pow(e.t_per_move * move_T, 2) +
                                         std::pow(e.t_per_turn * turn_T, 2)) / 2.0);
  e.map_rot_rad = std::sqrt(e.rot_rad * e.rot_rad + (e.walk_rot_rad * e.walk_rot_rad * turnover + std::pow(e.rot_per_turn * turn_T, 2)) / 2.0);
  e.time_s = std::max(e.time_rot_s, e.time_t_s);
}

}  // namespace

PoseErrorEstimate estimatePoseError(const FramePairs& fp, const NoiseEstimate& noise, double clock_offset_s, const CalibrationParams& p) {
  PoseErrorEstimate e;
  std::vector<PairMeasure> all;
  const int turnover = turnoverPairs(fp, noise, clock_offset_s, p, all, e);
  double excess = 0;
  for (const auto& m : all)
    if (m.ok && m.gap == 1) ++e.pairs, e.samples += m.used, excess += m.delta.tail<3>().squaredNorm() / 3;
  if (turnover == 0 || e.pairs == 0) return e;
  e.excess_var_m2 = excess / e.pairs;
  e.turnover_frames = turnover;
  int full = 0, okc = 0;
  for (const auto& m : all) okc += m.ok, full += m.ok && m.full;
  if (full * 2 < okc) {
    // A scene that fixes only some directions: white error from the one-frame pairs' free fit.
    std::vector<PairMeasure> one;
    for (const auto& m : all)
      if (m.gap == 1) one.push_back(m);
    double vr = 0, vt = 0;
    fitFreeDirections(one, vr, vt);
    e.t_m = e.map_t_m = std::sqrt(vt / 2);
    e.rot_rad = e.map_rot_rad = std::sqrt(vr / 2);
    return e;
  }
  const std::vector<double> r = fitParts(all, 0), t = fitParts(all, 1);
  e.rot_rad = std::sqrt(r[0]), e.walk_rot_rad = std::sqrt(r[1]), e.time_rot_s = std::sqrt(r[2]);
  e.rot_per_turn = std::sqrt(r[3] / 3.0);  // per axis, per unit of motion
  e.t_m = std::sqrt(t[0]), e.walk_t_m = std::sqrt(t[1]), e.time_t_s = std::sqrt(t[2]);
  e.t_per_move = std::sqrt(t[3] / 3.0), e.t_per_turn = std::sqrt(t[4] / 3.0);
  e.walk = e.walk_t_m > 0 || e.walk_rot_rad > 0;
  e.turnover_s = turnover * frameSpacing(fp);
  mapError(all, turnover, e.turnover_s, e);
  return e;
}

}  // namespace mabdi
