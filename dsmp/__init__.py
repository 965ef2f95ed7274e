"""dsmp: learn robot motions from demonstrations as dynamical systems.

Implements Gribovskaya & Billard, "Learning Nonlinear Multi-Variate Motion Dynamics for
Real-Time Position and Orientation Control of Robotic Manipulators": a Gaussian Mixture Model
over ``[state; velocity]`` read out by Gaussian Mixture Regression (Eq. 4-7), one dynamical
system for the end-effector's position and one for its orientation (Eq. 8).
"""

__version__ = "0.1.0"
