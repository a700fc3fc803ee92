"""The paper's two networks, built on :class:`sysid.train.NARXRegressor`.

* :mod:`sysid.networks.inverse` -- the inverse damper model (paper eq. 6): commanded current from
  ``|xdot(k..k-3)|`` and ``|f(k..k-3)|``.
* :mod:`sysid.networks.reference` -- the reference controller (paper section 3.2): the gain-normalised
  force of the ideal friction + negative-stiffness damper from ``x`` and ``xdot`` at ``k..k-5``.
"""
