// The adaptive law's projection onto physically consistent parameters, as the Law holds it:
// an incomplete type, defined in consistency.cpp (consistency.hpp's ConsistentProjection), so
// that only that file compiles its eigen-solvers and only with Eigen's headers.
#pragma once

#include <Eigen/Core>

#include <array>

namespace stack_laws {

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;

struct Projection;
struct ProjectionDeleter {
  void operator()(Projection * p) const;
};
// consistency.cpp (Eigen only): the projection from Γ' (G, p × p, its metric's inverse), the
// pseudo-inertia basis (40 × 4: E_k its rows 4k to 4k + 3), stop, rounds and the layer δ;
// θ̂ projected in place; its counts (steps projected, most rounds, capped steps); one
// projection of θ̂ by a new one, returning the rounds it took
Projection * new_projection(const Mat & G, const Mat & basis, double stop, int rounds,
                            double layer);
void project(Projection & projection, Eigen::Ref<Vec> theta);
void reset(Projection & projection);
std::array<long, 3> counts(const Projection & projection);
int project_once(const Mat & G, const Mat & basis, double stop, int rounds, double layer,
                 Eigen::Ref<Vec> theta);

}  // namespace stack_laws
