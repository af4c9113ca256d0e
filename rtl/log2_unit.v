// log2_unit: texsim's log2 unit (models/src/units/log2.rs). log2 of x = in / 2^IN_F > 0 at
// OUT_F fraction bits: the leading one's position p gives the integer part p − IN_F; the 48-bit
// mantissa fraction below it indexes the table of log2(1 + i/2^k) at OUT_F + 4 fraction bits
// (the ROM file `texsim vectors` writes, STAGE.log2.hex; 2^k + 1 entries), interpolated
// linearly with the remaining bits (or the nearest entry); the sum is rounded half-even to
// OUT_F bits. x = 0 is the caller's case (−∞). Combinational; the ROM is read by continuous
// assignments on its index, so a simulator follows two words, not all of them.
`timescale 1ns/1ps
module log2_unit #(
    parameter IN_W = 62,           // bits of the (unsigned) input
    parameter IN_F = 16,           // its fraction bits
    parameter LUT_BITS = 6,        // the log2 unit's keys: lut_bits, interpolate, out_frac_bits
    parameter INTERP = 1,
    parameter OUT_F = 16,
    parameter OUT_W = OUT_F + 10,  // bits of the (signed) result
    parameter TABLE = "lod.log2.hex"
) (
    input  wire        [IN_W-1:0]  x,
    output reg  signed [OUT_W-1:0] y
);
    localparam MB = 48;            // the mantissa fraction's bits
    localparam G = OUT_F + 4;      // the table's fraction bits
    localparam REST = MB - LUT_BITS;
    localparam XW = (IN_W > MB ? IN_W : MB) + G + 16;
`include "fixed_functions.vh"

    reg [G:0] rom [0:(1 << LUT_BITS)];
    initial $readmemh(TABLE, rom);

    reg [LUT_BITS-1:0] idx;
    reg [XW-1:0] m;
    reg signed [XW-1:0] rest, a, b, frac, int_part, total;
    integer p, i;
    wire [G:0] entry_a = rom[idx];
    wire [G:0] entry_b = rom[idx + 1];
    wire signed [XW-1:0] one = 1;

    // The leading one and the table index.
    always @* begin
        p = 0;
        for (i = 0; i < IN_W; i = i + 1)
            if (x[i]) p = i;
        m = x;
        m = (p >= MB) ? (m >> (p - MB)) : (m << (MB - p));
        idx = (m >> REST) & ((1 << LUT_BITS) - 1);
        rest = m & ((one << REST) - 1);
    end

    // The table's interpolation, the integer part, the rounding.
    always @* begin
        a = entry_a;
        b = entry_b;
        if (INTERP != 0)
            frac = a + (((b - a) * rest) >>> REST);
        else
            frac = rest[REST-1] ? b : a;
        int_part = p - IN_F;
        total = (int_part <<< G) + frac;
        total = round_right(total, 4, 2);
        y = total[OUT_W-1:0];
    end
endmodule
