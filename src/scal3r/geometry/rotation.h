// Rotation helpers: quaternion component orders, 6-D rotation parameterisation, re-orthonormalisation
// and rotation angles as evo/SciPy compute them.
//
// Quaternion component order is always in the name: Eigen stores [x, y, z, w] in memory but its
// constructor takes (w, x, y, z). TUM files are "tx ty tz qx qy qz qw", EuRoC CSVs "qw qx qy qz".
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace scal3r {

// Quaternion from components given in the order the name states. Not normalised.
Eigen::Quaterniond QuaternionFromXyzw(double x, double y, double z, double w);
Eigen::Quaterniond QuaternionFromWxyz(double w, double x, double y, double z);
// Components of q in the order the name states.
Eigen::Vector4d QuaternionToXyzw(const Eigen::Quaterniond& q);
Eigen::Vector4d QuaternionToWxyz(const Eigen::Quaterniond& q);

// Rotation matrix of a quaternion after normalising it (as evo's quaternion_matrix does).
// Throws scal3r::Error when the quaternion is (numerically) zero or not finite.
Eigen::Matrix3d RotationMatrixFromQuaternion(const Eigen::Quaterniond& q);

// The 6-D rotation representation of the Scal3R relative-pose head (spec scal3r-cut3r.md 1.5):
// Gram-Schmidt on rows, x = a/|a|, z = (x cross b)/|x cross b|, y = z cross x, R = [x; y; z]
// (x, y, z are the rows of R). `ab` is [a0 a1 a2 b0 b1 b2].
Eigen::Matrix3d RotationFrom6d(const Eigen::Matrix<double, 6, 1>& ab);

// The rotation nearest to `matrix` in Frobenius norm: U diag(1, 1, det(U V^T)) V^T from its SVD.
Eigen::Matrix3d OrthonormalizeRotation(const Eigen::Matrix3d& matrix);

// Quaternion of a 3x3 matrix by Markley's method as SciPy's Rotation.from_matrix applies it (pick
// the largest of trace and the diagonal, extract, normalise), without re-orthonormalising first.
// For slightly non-orthonormal matrices this is what evo's angle metrics see.
Eigen::Quaterniond QuaternionFromMatrixLikeScipy(const Eigen::Matrix3d& matrix);

// Rotation angle in [0, pi] of the (possibly non-orthonormal) matrix as evo reports it:
// |rotvec| of SciPy's from_matrix, i.e. 2 atan2(|q.vec|, |q.w|) of the normalised quaternion above.
double RotationAngleRad(const Eigen::Matrix3d& matrix);

inline double RadToDeg(double rad) { return rad * (180.0 / M_PI); }
inline double DegToRad(double deg) { return deg * (M_PI / 180.0); }

}  // namespace scal3r
