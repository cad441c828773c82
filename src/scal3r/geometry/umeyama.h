// Umeyama's least-squares similarity between two point sets.
#pragma once

#include <Eigen/Core>

#include "scal3r/geometry/sim3.h"

namespace scal3r {

// Umeyama, "Least-squares estimation of transformation parameters between two point patterns"
// (PAMI 1991): the dst_from_src = (s, R, t) minimising sum_i |dst_i - (s R src_i + t)|^2.
//   mu_x, mu_y = means of src and dst; sigma_x^2 = mean |src_i - mu_x|^2;
//   C = 1/n sum (dst_i - mu_y)(src_i - mu_x)^T = U D V^T;  S = diag(1, 1, -1) if det(U) det(V) < 0;
//   R = U S V^T;  s = tr(D S) / sigma_x^2 (with_scale) or 1;  t = mu_y - s R mu_x.
// src and dst are 3xN with the same N >= 2. Throws scal3r::Error for mismatched sizes and for a
// degenerate covariance (rank < 2, e.g. all points on one spot), as evo does.
Sim3d EstimateUmeyama(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst, bool with_scale);

}  // namespace scal3r
