"""Drive drivers: what stands where ``plant_node`` stands in a real cell.

A vendor's EtherCAT or CANopen master publishes ``joint_states`` and applies ``drive_command``
(msg_docs/README.md). ``driver_node.DriverNode`` is that node, complete (stamps, QoS, watchdog,
effort echo, second-commander FAULT and re-arm, lifecycle, diagnostics); what is left for a
vendor is a ``hardware.DriveHardware``: ``read()`` the encoders and ``write()`` the torques.
``simulated.SimulatedDrives`` is the simulated mechanism behind that interface (the console
script ``drive_driver``); ``pmech check-driver`` (``checker.py``) tells a driver's author what
is wrong with theirs.
"""
