// The collision rows of a QP law in one call (collision.cpp: the only file that sees
// Pinocchio's collision headers and coal's): Collision.rows of stack/collision/distance.py,
// which stays the reference (tests/test_kernels.py holds the two to 1e-12). Its interface sees
// no coal type, so module.cpp binds it without those headers.
#pragma once

#include "law.hpp"

#include <vector>

namespace stack_laws {

class CollisionRows {
 public:
  // the rows of one call: the pairs' indices, d (m,) [m], n (m, 3), J (m, nv), and with v
  // d_dot (m,) [m/s] and drift (m,) [m/s²]
  struct Rows {
    std::vector<int> index;
    Vec d, d_dot, drift;
    Mat n, J;
  };

  // params: "pairs" (P, 2) the pairs' geometry indices, "centres" (G, 3) [m] and "radii" (G,)
  // [m] each geometry's bounding sphere in its shape's own frame (radius padded, as
  // stack.collision.bounds has it), "support" (njoints, nv) the joints' support masks
  // (stack.collision.distance.support_mask), "hulls" (convex hulls: coal's normals; else
  // meshes, the normal from the witness points), "broad_phase" (the sphere bounds pick the
  // pairs; else every pair is computed)
  CollisionRows(bp::object model, bp::dict params);

  // (index list, d (m,), n (m, 3), J (m, nv)) of the pairs closer than `influence` [m] at q,
  // and with v (not None) d_dot (m,) and drift (m,) too: the forward kinematics, the joints'
  // Jacobians (with v their rate) and the geometries' placements left in data and gdata, and
  // each computed pair's distance result in gdata, as Collision.rows leaves them
  bp::tuple rows(bp::object data, bp::object geom, bp::object gdata, bp::object q,
                 bp::object v, double influence);
  // the same into `out`, for the QP laws' compiled step (qp_laws.cpp): v null for no rates
  void compute(const bp::object & data, const bp::object & geom, const bp::object & gdata,
               const Vec & q, const Vec * v, double influence, Rows & out);

 private:
  const Model & model_;
  bp::object model_obj_;  // keeps the model alive
  std::vector<std::pair<int, int>> pairs_;
  Mat centres_;  // (G, 3)
  Vec radii_;
  Mat support_;  // (njoints, nv)
  bool hulls_, broad_phase_;
  Vec q_, v_;
  std::vector<double> d_buf_;  // compute's distances of the near pairs
  Rows out_;                   // rows()'s, before NumPy
};

}  // namespace stack_laws
