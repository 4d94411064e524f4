"""The names of the controller configurations the bench compares (SPEC §3).

``proposed`` is this bench's Algorithm 1, ``paper`` Algorithm 1 as the paper prints it and
``reference`` the paper's reference. What each one sets is
:meth:`safety_core.supervisor.SupervisorParams.for_method`; the names live here, apart, so that
the command line can offer them without loading the safety core.
"""

METHODS = ("proposed", "paper", "reference")
