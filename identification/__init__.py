"""System identification of both actuators from a session recording (sec. 3 of Zeiss et al.
2020): the step-response fits of the ankle prosthesis and the Bowden actuator, the
quadratic cable spring, and the device-parameter file they produce.

Dataflow: `recordings.session_reader.read_session` -> `session_cut` (the experiments and
their windows) -> `step_fit`, `spring_fit` -> `identify` (the whole recording) ->
`device_file`, `figures`, `report_text`. It imports contract, recordings and
drivers.params only (tests/test_architecture.py); `biartic identify` is its front end.
"""
