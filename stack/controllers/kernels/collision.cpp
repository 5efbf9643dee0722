// CollisionRows (collision.hpp): Collision.rows of stack/collision/distance.py in C++, the
// same arithmetic in the same order (its module docstring has the equations).

#include "collision.hpp"

#include <boost/python.hpp>
#include <pinocchio/algorithm/geometry.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/collision/distance.hpp>
#include <pinocchio/multibody/geometry.hpp>

#include <cmath>
#include <limits>

namespace stack_laws {

namespace {
using Vec3 = Eigen::Vector3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;

// W = [n; p × n] at witness point p with normal n (witness_wrench)
Vec6 wrench(const Vec3 & p, const Vec3 & n) {
  Vec6 w;
  w << n, p.cross(n);
  return w;
}
}  // namespace

CollisionRows::CollisionRows(bp::object model, bp::dict params)
    : model_(bp::extract<const Model &>(model)()), model_obj_(model) {
  const Mat pairs = to_matrix(params["pairs"], bp::len(params["pairs"]), 2, "pairs");
  for (Eigen::Index k = 0; k < pairs.rows(); ++k)
    pairs_.emplace_back(static_cast<int>(pairs(k, 0)), static_cast<int>(pairs(k, 1)));
  const auto n_geoms = static_cast<Eigen::Index>(bp::len(params["radii"]));
  centres_ = to_matrix(params["centres"], n_geoms, 3, "centres");
  radii_.resize(n_geoms);
  read_vector(bp::object(params["radii"]).ptr(), radii_, "radii");
  support_ = to_matrix(params["support"], model_.njoints, model_.nv, "support");
  hulls_ = bp::extract<bool>(params["hulls"]);
  broad_phase_ = bp::extract<bool>(params["broad_phase"]);
  q_.resize(model_.nq);
  v_.resize(model_.nv);
}

bp::tuple CollisionRows::rows(bp::object data_obj, bp::object geom_obj, bp::object gdata_obj,
                              bp::object q, bp::object v, double influence) {
  const bool with_v = !v.is_none();
  read_vector(q.ptr(), q_, "q");
  if (with_v) read_vector(v.ptr(), v_, "v");
  compute(data_obj, geom_obj, gdata_obj, q_, with_v ? &v_ : nullptr, influence, out_);
  const auto m = static_cast<Eigen::Index>(out_.index.size());
  const Eigen::Index nv = model_.nv;
  double *d_out, *n_out, *J_out;
  bp::object d_arr = new_vector(m, &d_out), n_arr = new_matrix(m, 3, &n_out),
             J_arr = new_matrix(m, nv, &J_out);
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  VecMap(d_out, m) = out_.d;
  Eigen::Map<RowMajor>(n_out, m, 3) = out_.n;
  Eigen::Map<RowMajor>(J_out, m, nv) = out_.J;
  bp::list index;
  for (const int k : out_.index) index.append(k);
  if (!with_v) return bp::make_tuple(index, d_arr, n_arr, J_arr);
  double *d_dot_out, *drift_out;
  bp::object d_dot_arr = new_vector(m, &d_dot_out), drift_arr = new_vector(m, &drift_out);
  VecMap(d_dot_out, m) = out_.d_dot;
  VecMap(drift_out, m) = out_.drift;
  return bp::make_tuple(index, d_arr, n_arr, J_arr, d_dot_arr, drift_arr);
}

void CollisionRows::compute(const bp::object & data_obj, const bp::object & geom_obj,
                            const bp::object & gdata_obj, const Vec & q, const Vec * v,
                            double influence, Rows & out) {
  Data & data = bp::extract<Data &>(data_obj)();
  const auto & geom = bp::extract<const pinocchio::GeometryModel &>(geom_obj)();
  auto & gdata = bp::extract<pinocchio::GeometryData &>(gdata_obj)();
  const bool with_v = v != nullptr;
  if (with_v) {
    pinocchio::computeJointJacobiansTimeVariation(model_, data, q, *v);
  } else {
    pinocchio::computeJointJacobians(model_, data, q);
  }
  pinocchio::updateGeometryPlacements(model_, data, geom, gdata);

  // the pairs within `influence`: the broad phase's candidates (SphereBounds.lower_bounds),
  // then coal's distance of each
  const bool all = std::isinf(influence) || !broad_phase_;
  std::vector<int> & near = out.index;
  near.clear();
  d_buf_.clear();
  for (std::size_t k = 0; k < pairs_.size(); ++k) {
    if (!all) {
      Vec3 c[2];
      const int g[2] = {pairs_[k].first, pairs_[k].second};
      for (int s = 0; s < 2; ++s) {
        const auto & obj = geom.geometryObjects[g[s]];
        const Vec3 local = obj.placement.act(Vec3(centres_.row(g[s]).transpose()));
        c[s] = data.oMi[obj.parentJoint].act(local);
      }
      const double bound = (c[0] - c[1]).norm() - (radii_[g[0]] + radii_[g[1]]);
      if (!(bound < influence)) continue;
    }
    const double distance = pinocchio::computeDistance(geom, gdata, k).min_distance;
    if (distance < influence) {
      near.push_back(static_cast<int>(k));
      d_buf_.push_back(distance);
    }
  }
  const auto m = static_cast<Eigen::Index>(near.size());
  const Eigen::Index nv = model_.nv;
  out.d.resize(m), out.n.resize(m, 3), out.J.resize(m, nv);
  out.d_dot.resize(with_v ? m : 0), out.drift.resize(with_v ? m : 0);
  for (Eigen::Index r = 0; r < m; ++r) {
    const int k = near[r];
    const double d = d_buf_[r];
    const auto & res = gdata.distanceResults[k];
    const Vec3 ends[2] = {res.nearest_points[0], res.nearest_points[1]};
    Vec3 n = res.normal;
    if (!hulls_ && d > 1e-12) n = (ends[1] - ends[0]) / d;  // a mesh pair: p_b − p_a = d n
    out.d[r] = d;
    out.n.row(r) = n.transpose();
    const int joints[2] = {static_cast<int>(geom.geometryObjects[pairs_[k].first].parentJoint),
                           static_cast<int>(geom.geometryObjects[pairs_[k].second].parentJoint)};
    double rate[2] = {0.0, 0.0}, acc[2] = {0.0, 0.0};
    out.J.row(r).setZero();
    for (int s = 0; s < 2; ++s) {
      const Vec6 W = wrench(ends[s], n);
      const auto mask = support_.row(joints[s]);
      const double sign = s == 0 ? -1.0 : 1.0;  // J_d = (row of b) − (row of a)
      out.J.row(r) += sign * (W.transpose() * data.J).cwiseProduct(mask);
      if (with_v) {  // Collision._rates: V = J (mask ∘ v), A = J̇ (mask ∘ v) of side s's body
        const Vec mv = mask.transpose().cwiseProduct(*v);
        const Vec6 V = data.J * mv, A = data.dJ * mv;
        const Vec3 omega = V.tail<3>();
        const Vec3 p_dot = V.head<3>() + omega.cross(ends[s]);
        rate[s] = W.dot(V);
        acc[s] = W.dot(A) + omega.dot(p_dot.cross(n));
      }
    }
    if (with_v) {
      out.d_dot[r] = rate[1] - rate[0];
      out.drift[r] = acc[1] - acc[0];
    }
  }
}

}  // namespace stack_laws
