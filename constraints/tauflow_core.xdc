# tauflow_core: timing constraints of the core itself (out-of-context synthesis, or as
# the scoped constraints of the IP inside a block design).  Shared by both boards.
#
# The clock: 150 MHz, the default build's target (rtl/pipeline.py BUILDS["default"]
# .clock_mhz; tests/test_constraints.py checks the two agree).  At 150 MHz the default
# build's 63.4 cycles per pixel give 30.8 frames/s at 320x240.
create_clock -name tauflow_clk -period 6.667 [get_ports clk]

# Ports: every input and output of the core is synchronous to clk.  Out of context, the
# logic outside (VDMA, interconnect, PS) is budgeted 40% of the period on each side; in a
# block design Vivado times the real paths and these do not apply.
set tauflow_io [expr {0.4 * 6.667}]
set_input_delay  -clock tauflow_clk $tauflow_io [get_ports -filter {DIRECTION == IN && NAME != clk}]
set_output_delay -clock tauflow_clk $tauflow_io [get_ports -filter {DIRECTION == OUT}]

# rst is synchronous and active high: timed like any input, no false path.
