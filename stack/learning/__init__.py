"""A residual torque learned from the arm's own runs (Nguyen-Tuong, Seeger and Peters,
"Computed torque control with nonparametric regression models", ACC 2008): :mod:`.data`
(samples and residuals from logs), :mod:`.fit` (scikit-learn Gaussian processes on an
inducing set), :mod:`.residual` (the saved arrays and their NumPy prediction) and
:mod:`.outputs` (the files learn.py writes). The law that uses it is
:class:`stack.controllers.learned.LearnedComputedTorque`."""
