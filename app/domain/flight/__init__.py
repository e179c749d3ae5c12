"""The flight: the flight model a contract promises (:mod:`.model`) and the conformance monitor's rules
(:mod:`.conformance`). Independent of the planner and of contract fitting.
"""
