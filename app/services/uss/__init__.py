"""The ASTM F3548-21 USS interface: our intents published, peers' intents taken in, subscriptions.

:mod:`.publishing` (wire shape, peers' reads, notifications), :mod:`.foreign_intents` (peers' intents
planned around), :mod:`.subscriptions`, :mod:`.telemetry` (the off-nominal telemetry GET) and
:mod:`.reports` (makeUssReport). Depends on the shared kernel only.
"""
