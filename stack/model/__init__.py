"""The robot model floor: a URDF or a catalogued name to a Pinocchio model, its validation,
meshes, catalogue, joint axes and limits, and whether the optimal-control libraries run on
this Pinocchio."""
