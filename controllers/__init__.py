"""The robot's brain, pure numpy (and Pinocchio for the arm): no MuJoCo, no rendering.

* :mod:`controllers.camera` – camera conventions and the pinhole model (the one place);
* :mod:`controllers.interaction` – L(z, s) = [A B], A = D(z) C(s) (eqs. 3–4);
* :mod:`controllers.depth` – assumed depth distributions ẑ;
* :mod:`controllers.ibvs` – the law e = L̂⁺(s − s*), v = −λe (eq. 6);
* :mod:`controllers.stability` – Q = −L̂⁺L, Q11, Routh–Hurwitz, the sufficient condition (§III);
* :mod:`controllers.maps` – planar stability maps (Fig. 1) and δ-space regions (Fig. 2);
* :mod:`controllers.outcome` – how a run ends (named outcomes, a pure monitor);
* :mod:`controllers.kinematics` – Pinocchio Panda: camera pose, LOCAL Jacobian, DLS, IK;
* :mod:`controllers.lie`, :mod:`controllers.paper`, :mod:`controllers.errors`;
* :mod:`controllers.arrays` (read-only copies), :mod:`controllers.assets` (the data files).
"""
