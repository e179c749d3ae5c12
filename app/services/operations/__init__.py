"""Our operations from intent to decision: submit, modify, cancel, plan, the contract job and its commit.

The flow: :mod:`.submit` plans an intent under the airspace lock (:mod:`.planning`), stores it with its
reservation and enqueues the contract job; :mod:`.contract_job` flies the Monte-Carlo fleet
(:mod:`.monte_carlo`) and :mod:`.contract_commit` proves and accepts the contract under the lock.
:mod:`.lifecycle` makes every state change (with its OVN and notices), :mod:`.events` records what the
operator is told, :mod:`.janitor` holds the rules that nothing stays Planned for ever, :mod:`.queries`
the lock-free reads, :mod:`.readiness` the readiness probe.
"""
