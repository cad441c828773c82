// Rigid3d and fixed-size Eigen values in a BinaryArchive (util/binary_archive.h), bit for bit.
#pragma once

#include <map>

#include <Eigen/Core>

#include "scal3r/geometry/rigid3.h"
#include "scal3r/util/binary_archive.h"

namespace scal3r {

template <typename Derived>
void PutEigen(BinaryWriter& w, const Eigen::MatrixBase<Derived>& m) {
  const typename Derived::PlainObject plain = m;
  w.PutArray(plain.data(), static_cast<size_t>(plain.size()));
}
template <typename Matrix>
Matrix GetEigen(BinaryReader& r) {
  Matrix m;
  r.GetArray(m.data(), static_cast<size_t>(m.size()));
  return m;
}

inline void PutRigid(BinaryWriter& w, const Rigid3d& x) {
  w.PutArray(x.rotation().quaternion().coeffs().data(), 4);
  w.PutArray(x.translation().data(), 3);
}
inline Rigid3d GetRigid(BinaryReader& r) {
  Eigen::Quaterniond q;
  r.GetArray(q.coeffs().data(), 4);
  const Eigen::Vector3d t = GetEigen<Eigen::Vector3d>(r);
  return Rigid3d(SO3d::FromUnitQuaternionExactly(q), t);
}

template <typename Key>
void PutRigidMap(BinaryWriter& w, const std::map<Key, Rigid3d>& m) {
  w.Put<uint64_t>(m.size());
  for (const auto& [k, x] : m) {
    w.Put(k);
    PutRigid(w, x);
  }
}
template <typename Key>
std::map<Key, Rigid3d> GetRigidMap(BinaryReader& r) {
  std::map<Key, Rigid3d> m;
  const uint64_t n = r.GetCount(sizeof(Key) + 7 * sizeof(double));
  for (uint64_t i = 0; i < n; ++i) {
    const Key k = r.Get<Key>();
    m.emplace_hint(m.end(), k, GetRigid(r));
  }
  return m;
}
inline void PutRigidVector(BinaryWriter& w, const std::vector<Rigid3d>& v) {
  w.Put<uint64_t>(v.size());
  for (const Rigid3d& x : v) PutRigid(w, x);
}
inline std::vector<Rigid3d> GetRigidVector(BinaryReader& r) {
  std::vector<Rigid3d> v(r.GetCount(7 * sizeof(double)));
  for (Rigid3d& x : v) x = GetRigid(r);
  return v;
}

}  // namespace scal3r
