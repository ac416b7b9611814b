"""Vehicle transports: each implements :class:`~borinot_runtime.interfaces.FlightController`
or :class:`~borinot_runtime.interfaces.JointDriver` over one wire protocol."""
