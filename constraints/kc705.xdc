# KC705 (XC7K325T-2FFG900C): the core in a MicroBlaze or PCIe design.
#
# Read with tauflow_core.xdc.  The core's ports connect to AXI IP (VDMA, interconnect,
# MIG for the DDR3 frame store), not to package pins.  Its 150 MHz clock comes from an
# MMCM on the board's 200 MHz system clock (SYSCLK_P/N, UG810: pins AD12 /
# AD11, LVDS) or from the MIG's ui_clk; Vivado derives it from the MMCM, so the
# create_clock of tauflow_core.xdc is for out-of-context runs only.
#
# Nothing here has been through Vivado: this machine has no Xilinx tools.

# Pins of the board-level wrapper that instantiates the MMCM and the core:
set_property -dict {PACKAGE_PIN AD12 IOSTANDARD LVDS} [get_ports sysclk_p]
set_property -dict {PACKAGE_PIN AD11 IOSTANDARD LVDS} [get_ports sysclk_n]
create_clock -name sysclk -period 5.000 [get_ports sysclk_p]
