"""The plant models (pure core): arm parameters, closed-form dynamics, URDF arms through
Pinocchio, the effort limits of an arm, disturbance profiles and the simulated plant."""
