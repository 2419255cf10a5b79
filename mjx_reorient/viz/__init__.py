"""Seeing plans: videos and key-frame strips (:mod:`.render`), the anytime curve (:mod:`.plot`)
and an interactive 3D page in the browser (:mod:`.view`).

A viewing layer above the solvers: it imports ``world`` and ``motion``, nothing imports it.
"""
