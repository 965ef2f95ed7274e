"""Control: the optimal-control inverse kinematics (Eq. 9-10)."""
