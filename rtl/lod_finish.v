// lod_finish: the last steps of texsim's LOD (lod.rs, `finish` and `split`): λ (at UNIT_F
// fraction bits, or ±∞) plus the bias, clamped to [max(min_lod, 0), min(max_lod, levels − 1)],
// rounded into lod.lambda and saturated, then split into the finer level and the weight of the
// next (0 at the top level). Combinational.
`timescale 1ns/1ps
module lod_finish #(
    parameter LAMBDA_W = 28,       // bits of the unclamped λ input (signed)
    parameter UNIT_F = 17,         // its fraction bits: the log2 unit's plus one (the ½)
    parameter LEVELS = 9,          // the texture's level count
    parameter L_W = 16,            // lod.lambda bits (signed), fraction bits, rounding
    parameter L_F = 8,
    parameter L_R = 2,
    parameter signed [63:0] BIAS = 0,       // lod.bias, min_lod, max_lod on the lambda grid
    parameter signed [63:0] MIN_LOD = 0,    // (raw values)
    parameter signed [63:0] MAX_LOD = 256000
) (
    input  wire signed [LAMBDA_W-1:0] unclamped,
    input  wire                       pos_inf,
    input  wire                       neg_inf,
    output wire        [L_W-1:0]      lambda,
    output wire        [5:0]          level,
    output wire        [L_W-1:0]      frac
);
    localparam WIDE = (UNIT_F > L_F) ? UNIT_F : L_F;
    localparam XW = LAMBDA_W + L_W + WIDE + 72;
`include "fixed_functions.vh"

    wire signed [XW-1:0] one = 1;
    reg signed [XW-1:0] l, bias, clamped, lo, hi, top, lam, level_v, frac_v;

    always @* begin
        top = LEVELS - 1;
        top = top <<< L_F;
        lo = (MIN_LOD > 0) ? MIN_LOD : 0;
        lo = lo <<< (WIDE - L_F);
        hi = (MAX_LOD < top) ? MAX_LOD : top;
        hi = hi <<< (WIDE - L_F);
        if (hi < lo) hi = lo;
        if (pos_inf)
            clamped = hi;
        else if (neg_inf)
            clamped = lo;
        else begin
            l = unclamped;
            bias = BIAS;
            clamped = (l <<< (WIDE - UNIT_F)) + (bias <<< (WIDE - L_F));
            clamped = (clamped < lo) ? lo : (clamped > hi) ? hi : clamped;
        end
        lam = saturate(requantize(clamped, WIDE, L_F, L_R), L_W - 1, 1);
        level_v = ((lam > 0) ? lam : 0) >>> L_F;
        if (level_v + 1 >= LEVELS) begin
            level_v = LEVELS - 1;
            frac_v = 0;
        end else begin
            frac_v = ((lam > 0) ? lam : 0) & ((one <<< L_F) - 1);
        end
    end

    assign lambda = lam[L_W-1:0];
    assign level = level_v[5:0];
    assign frac = frac_v[L_W-1:0];
endmodule
