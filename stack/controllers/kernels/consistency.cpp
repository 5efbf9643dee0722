// The adaptive law's projection onto physically consistent parameters (consistency.hpp, the
// twin of stack/controllers/consistency.py) behind law.hpp's Projection: Eigen only, no
// Pinocchio or Python headers (the Law reads its parameters in adaptive.cpp and law.cpp).

#include "projection.hpp"

#include "consistency.hpp"

namespace stack_laws {

struct Projection : stack_consistency::ConsistentProjection {};

void ProjectionDeleter::operator()(Projection * p) const { delete p; }

namespace {
void set_up(stack_consistency::ConsistentProjection & proj, const Mat & G, const Mat & basis,
            double stop, int rounds, double layer) {
  proj.G = G;
  for (int k = 0; k < 10; ++k) proj.E[k] = basis.middleRows(4 * k, 4);
  proj.stop = stop, proj.rounds = rounds, proj.layer = layer;
}
}  // namespace

Projection * new_projection(const Mat & G, const Mat & basis, double stop, int rounds,
                            double layer) {
  auto * proj = new Projection();
  set_up(*proj, G, basis, stop, rounds, layer);
  return proj;
}

void project(Projection & projection, Eigen::Ref<Vec> theta) { projection(theta); }
void reset(Projection & projection) { projection.reset(); }

std::array<long, 3> counts(const Projection & projection) {
  return {projection.active_steps, projection.rounds_max, projection.capped_steps};
}

int project_once(const Mat & G, const Mat & basis, double stop, int rounds, double layer,
                 Eigen::Ref<Vec> theta) {
  stack_consistency::ConsistentProjection proj;
  set_up(proj, G, basis, stop, rounds, layer);
  proj(theta);
  return proj.rounds_max;
}

}  // namespace stack_laws
