"""The virtual pore network (VPN): the paper's §2.2 fluid model on the shared mesh.

:mod:`.channel_flow` (cubic law, two stratified layers), :mod:`.network` (pore balances, stability
limit, particle forces), :mod:`.options` (the ``[hydraulics]`` table), :mod:`.component`
(explicit, ``hydraulics.vpn``; its rates, exchange and saved state in :mod:`.rates`, :mod:`.exchange`
and :mod:`.state`) and :mod:`.implicit` (single-phase backward Euler,
``hydraulics.vpn_implicit``).
"""

from .channel_flow import (cubic_law_conductance, cubic_law_mass_flow, two_layer_conductances, two_layer_mass_flow,
                           two_layer_shear_zero)
from .component import VirtualPoreNetwork
from .options import VpnOptions, parse_options

__all__ = ["VirtualPoreNetwork", "VpnOptions", "cubic_law_conductance", "cubic_law_mass_flow", "parse_options",
           "two_layer_conductances", "two_layer_mass_flow", "two_layer_shear_zero"]
