"""The acoustic channel between the robots' modems (pure model; no I/O).

``AcousticChannel`` takes the place of the study's ``SimpleChannel`` (same ``send`` and
``receive``) and adds positions, modem profiles, queues, range tiers, collisions, half
duplex, the link budget and fault injection.
"""

from sim_bridge.acoustic.channel import OUTCOMES, AcousticChannel, Delivery
from sim_bridge.acoustic.faults import Faults, Impairment, from_fault, impairments_from
from sim_bridge.acoustic.link_budget import Environment, LinkBudget
from sim_bridge.acoustic.profiles import PROFILES, ModemProfile, profile_for
from sim_bridge.acoustic.queues import DEFAULT_RULES, QueueRule, TxQueue, frame_type

__all__ = [
    "DEFAULT_RULES",
    "OUTCOMES",
    "PROFILES",
    "AcousticChannel",
    "Delivery",
    "Environment",
    "Faults",
    "Impairment",
    "LinkBudget",
    "ModemProfile",
    "QueueRule",
    "TxQueue",
    "frame_type",
    "from_fault",
    "impairments_from",
    "profile_for",
]
