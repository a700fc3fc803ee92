"""Recipes that train or score networks with the closed loop in the training (the layer above
:mod:`sysid.control` and :mod:`sysid.networks`, below :mod:`sysid.search`).

:mod:`sysid.design.validation` scores inverse and reference networks in the closed loop on the validation
excitations (never the acceptance cases); the searches' closed-loop objective and the cards' closed-loop
checks use it. ``sysid.control`` and ``sysid.networks`` never import this package: a recipe of theirs that
needs the loop takes the check as an argument.
"""
