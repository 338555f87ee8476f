"""Pure control mathematics of the paper (Chen, Liao, Krasnov, Li, ITMO).

No I/O, no clocks, no CAN: plain floats in, plain floats out. Equation numbers refer to the
paper; ``docs/errata.md`` lists where the printed equations were corrected.
"""
