# ZC706 (XC7Z045-2FFG900C): the core in a Zynq design, clocked from the PS.
#
# Read with tauflow_core.xdc.  The core sits behind AXI (VDMA for video, the PS's GP
# port for AXI4-Lite, HP port for the DDR frame store), so none of its ports are package
# pins: there are no pin or I/O standard constraints to give.  The clock is FCLK_CLK0
# set to 150 MHz in the PS configuration; Vivado derives that clock from the PS7 IP, so
# the create_clock of tauflow_core.xdc is for out-of-context runs only.
#
# Nothing here has been through Vivado: this machine has no Xilinx tools.  The figures
# `make report` prints (Yosys synth_xilinx) are estimates, not timing closure.

# Where the 200 MHz board oscillator (SYSCLK_P/N, U64) is used instead of FCLK, through
# an MMCM to 150 MHz (UG954: pins H9 / G9, LVDS):
# set_property -dict {PACKAGE_PIN H9 IOSTANDARD LVDS} [get_ports sysclk_p]
# set_property -dict {PACKAGE_PIN G9 IOSTANDARD LVDS} [get_ports sysclk_n]
# create_clock -name sysclk -period 5.000 [get_ports sysclk_p]
