"""Contracts of operational volumes: the Monte-Carlo flight model, ellipse fitting, assembly, checks.

:mod:`.simulation` (the Monte-Carlo model and its simulator port), :mod:`.fitting` (ellipse OVs,
Mahalanobis validation, bloating), :mod:`.assembly` (a route's contract: :mod:`.sample_fits`,
:mod:`.footprint`, :mod:`.accuracy`), :mod:`.modes` (paper / sound / service), :mod:`.reachtube` (the
DryVR comparison) and :mod:`.check` (a contract against committed volumes and NFZs). Independent of the
planner.
"""
