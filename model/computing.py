"""Local computing, offloading, the UAV's computing and the bookkeeping of data and energy
(Section II-B).

Every function is elementwise and broadcasts over slots, users and batches.
"""

from __future__ import annotations

# Remaining data below one bit is a floating-point residue, not a task: a user holding less than
# a bit has finished (a departure from the paper's exact [.]^+, which would count a residue of
# 1e-9 bit as another slot of delay).
FINISHED_BELOW_BITS = 1.0


def local_bits(cpu_hz, slot_s, cycles_per_bit):
    """Bits computed locally in a slot, delta_t f_k / C_k. eq. (14a) (L_local) [bit]"""
    return cpu_hz * (slot_s / cycles_per_bit)


def local_energy_j(cpu_hz, slot_s, capacitance):
    """Energy of local computing in a slot, delta_t phi_k f_k^3. eq. (14b) (E_local) [J]"""
    f = cpu_hz
    return (slot_s * capacitance) * (f * f * f)


def offloaded_bits(secrecy_rate_bps, slot_s):
    """Bits offloaded in a slot, delta_t R^sec_k. eq. (15a) (Lkoff') [bit]"""
    return secrecy_rate_bps * slot_s


def transmit_energy_j(tx_power_w, slot_s, time_share=1.0):
    """Transmit energy in a slot, p_k delta_t (NOMA), or p_k delta_t / K over a TDMA share.

    eq. (15b) (Ekoff); the TDMA share (docs/model.md): the user transmits only in its 1/K of the
    slot. [J]
    """
    return tx_power_w * (slot_s * time_share)


def uav_cpu_hz(offloaded_bits_, slot_s, cycles_per_bit):
    """CPU frequency the UAV spends on one user's offloaded bits, L^off C_S / delta_t.

    eq. (16a) (fsk)
    """
    return offloaded_bits_ * (cycles_per_bit / slot_s)


def uav_computing_energy_j(cpu_hz, slot_s, capacitance):
    """Energy the UAV spends computing one user's bits, delta_t phi_S f_Sk^3. [J]

    eq. (16b) (Eskcom)
    """
    f = cpu_hz
    return (slot_s * capacitance) * (f * f * f)


def remaining_bits(remaining_bits_, local_bits_, offloaded_bits_):
    """Data left after a slot, [L_k(n) - L^loc_k(n) - L^off_k(n)]^+. eq. (23) (user data remain)

    A remainder under `FINISHED_BELOW_BITS` counts as finished (see its comment). [bit]
    """
    left = remaining_bits_ - local_bits_ - offloaded_bits_
    return left * (left >= FINISHED_BELOW_BITS)


def uav_energy_left_j(energy_left_j, flight_energy_j_, computing_energy_j):
    """UAV energy left above the reserve after a slot: E_S(n+1) - E_S^min.

    The residual-energy equation of Section II-B, one slot at a time: E_S(n+1) = E_S(n) -
    sum_k E^com_{S,k}(n) - E_S^fly(n); eq. (20) (ESN) asks that it stays >= 0 at the end. [J]
    """
    return energy_left_j - flight_energy_j_ - computing_energy_j
