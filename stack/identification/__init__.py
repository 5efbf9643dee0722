"""Parameter identification of an arm from its motion: :mod:`.excitation` (optimised Fourier
series), :mod:`.experiment` (the run on the plant and its sensors), :mod:`.regressor` (the
model τ = W θ and its base parameters), :mod:`.estimate` (derivatives, weighted least squares,
σ), :mod:`.consistent` (physically consistent full parameters by log-Cholesky) and
:mod:`.urdf_out` (the identified URDF)."""
