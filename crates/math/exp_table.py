#!/usr/bin/env python3
"""Prints the table of src/lib.rs (EXP_TABLE) and the split of ln2/N, from Python's decimal
at 60 digits: H[j] = 2^(j/N) rounded to the nearest double (CPython converts a Decimal to
float correctly rounded), tail[j] = (2^(j/N) - H[j]) / H[j] rounded, and the row
[bits(tail), bits(H) - (j << 45)] (the exponent's k >> 7 is added by the caller)."""
from decimal import Decimal, getcontext
import struct

getcontext().prec = 60
N = 128


def bits(f):
    return struct.unpack("<Q", struct.pack("<d", f))[0]


def double(b):
    return struct.unpack("<d", struct.pack("<Q", b))[0]


ln2 = Decimal(2).ln()
for j in range(N):
    exact = (ln2 * j / N).exp()
    h = float(exact)
    tail = float((exact - Decimal(h)) / Decimal(h))
    print(f"    [0x{bits(tail):016x}, 0x{(bits(h) - (j << 45)) % (1 << 64):016x}],")
# ln2/N with its low 20 mantissa bits cleared (k * hi exact for |k| < 2^20), and the rest.
hi = double(bits(float(ln2 / N)) & ~((1 << 20) - 1))
lo = float(ln2 / N - Decimal(hi))
print(f"LN2_N_HI = {hi.hex()}, LN2_N_LO = {lo.hex()}, N_LN2 = {float(N / ln2).hex()}")
