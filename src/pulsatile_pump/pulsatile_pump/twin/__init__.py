"""The digital twin of the lab rig: the real firmware ELF in simavr drives a simulated pump,
loop and flowmeter, read by a simulated DAQ on its own clock (docs/twin.md).

ROS-free: `pin_stream` reads the harness's pin stream, `plant` turns the pin's duty into flow,
`daq_clock` maps firmware time to the DAQ's clock, `daq` samples the flowmeter's voltage and
the sync pin, `server` runs them as one process, `daq_source` is flow_sensor's reader of it.
"""
