"""Tools that build and measure the core: ``make verilog`` (:mod:`.emit`), ``make stages``
(:mod:`.stages`), ``make report`` (:mod:`.report`, from :mod:`.netlist`,
:mod:`.synthesis`, :mod:`.throughput`, :mod:`.memory`, :mod:`.accuracy` and
:mod:`.render`).  They import the gateware (:mod:`tauflow.rtl`) and the simulators
(:mod:`tauflow.sim`); nothing imports them back.  Each writes under the folder it is
given (``--out``), never into the source tree."""
