"""drake_rodservo: vision-based shape servoing of elastic rods, simulated in Drake.

Reproduces Qi et al., "Adaptive Shape Servoing of Elastic Rods using Parameterized
Regression Features and Auto-Tuning Motion Controls". The algorithm cores (features,
perception, estimators, gains, control law) import no pydrake and can drive a real robot.
"""

__version__ = "0.1.0"
