// lod_unit: the texsim `lod` stage (models/src/stages/lod.rs), isotropic MIP-level selection:
// λ = ½·log2(max(|dX|², |dY|²)) + bias, clamped to [max(min_lod, 0), min(max_lod, levels − 1)],
// rounded into lod.lambda and split into level and weight. The lengths come from lod_lengths,
// the log2 from log2_unit (with the ROM file `texsim vectors` writes, lod.log2.hex), the rest
// from lod_finish. A zero footprint is λ = −∞, a saturated squared length +∞. Every rounding is
// the model's; the formats saturate (a `wrap` overflow in [lod] is not modelled here). The
// texture's size and level count are the testbench's state (docs/rtl.md). Combinational.
// Input word: u, v (UV_W bits each), dudx, dudy, dvdx, dvdy (D_W bits each), u at bit 0.
// Output word: lambda (L_W), level (6), frac (L_W), probes (7, = 1), half step (2 × STEP_W, 0).
`timescale 1ns/1ps
module lod_unit #(
    parameter UV_W = 55,           // interp.uv bits, sign included
    parameter D_W = 55,            // interp.deriv bits, sign included
    parameter D_F = 40,            // interp.deriv fraction bits
    parameter TEX_W = 256,         // the texture's level-0 width, height and level count
    parameter TEX_H = 256,
    parameter LEVELS = 9,
    parameter T_W = 49,            // lod.deriv_texels bits (signed), fraction bits, rounding
    parameter T_F = 24,
    parameter T_R = 2,
    parameter SQ_W = 62,           // lod.deriv_sq bits (unsigned), fraction bits, rounding
    parameter SQ_F = 16,
    parameter SQ_R = 2,
    parameter LUT_BITS = 6,        // lod.log2
    parameter INTERP = 1,
    parameter OUT_F = 16,
    parameter L_W = 16,            // lod.lambda bits (signed), fraction bits, rounding
    parameter L_F = 8,
    parameter L_R = 2,
    parameter signed [63:0] BIAS = 0,       // lod.bias, min_lod, max_lod on the lambda grid
    parameter signed [63:0] MIN_LOD = 0,    // (raw values)
    parameter signed [63:0] MAX_LOD = 256000,
    parameter STEP_W = 55,         // filter.probe_step bits (the half step's fields)
    parameter LOG2_TABLE = "lod.log2.hex"
) (
    input  wire [2*UV_W + 4*D_W - 1:0]        fragment,
    output wire [2*L_W + 13 + 2*STEP_W - 1:0] selection
);
    localparam LG_W = OUT_F + 10;  // ½·log2 of a squared length, signed

    wire [SQ_W-1:0] sx, sy, det;
    wire inf_x, inf_y, inf_det;
    lod_lengths #(.UV_W(UV_W), .D_W(D_W), .D_F(D_F), .TEX_W(TEX_W), .TEX_H(TEX_H), .T_W(T_W),
                  .T_F(T_F), .T_R(T_R), .SQ_W(SQ_W), .SQ_F(SQ_F), .SQ_R(SQ_R)) lengths (
        .fragment(fragment), .sx(sx), .sy(sy), .det(det),
        .inf_x(inf_x), .inf_y(inf_y), .inf_det(inf_det));

    wire pos_inf = inf_x || inf_y;
    wire [SQ_W-1:0] longest = (sx > sy) ? sx : sy;
    wire neg_inf = !pos_inf && longest == 0;

    wire signed [LG_W-1:0] half_log2;
    log2_unit #(.IN_W(SQ_W), .IN_F(SQ_F), .LUT_BITS(LUT_BITS), .INTERP(INTERP), .OUT_F(OUT_F),
                .OUT_W(LG_W), .TABLE(LOG2_TABLE)) log2 (.x(longest), .y(half_log2));

    wire [L_W-1:0] lambda, frac;
    wire [5:0] level;
    lod_finish #(.LAMBDA_W(LG_W), .UNIT_F(OUT_F + 1), .LEVELS(LEVELS), .L_W(L_W), .L_F(L_F),
                 .L_R(L_R), .BIAS(BIAS), .MIN_LOD(MIN_LOD), .MAX_LOD(MAX_LOD)) finish (
        .unclamped(half_log2), .pos_inf(pos_inf), .neg_inf(neg_inf),
        .lambda(lambda), .level(level), .frac(frac));

    assign selection = {{(2*STEP_W){1'b0}}, 7'd1, frac, level, lambda};
endmodule
