// aniso_unit: the texsim `aniso` stage (models/src/stages/aniso.rs), the anisotropic selection
// of footprint assembly (the paper's, EXT = 0) and of the Vulkan/EXT rule (EXT = 1). The major
// axis is the longer of dX, dY on squared lengths; the probe count N is the smallest allowed
// (footprint: powers of two; EXT: every integer), capped at MAX_PROBES, with N·det ≥ Pmax²
// (minor = the parallelogram's height, MINOR_SHORTER = 0) or N²·Pmin² ≥ Pmax² (minor = the
// shorter axis, MINOR_SHORTER = 1): the ratio is never divided out, so a zero det reaches the
// cap. λ = ½·log2(Pmax²) − log2 N (exact for powers of two, the log2 unit otherwise), then
// lod_finish; the half step is the major derivative vector divided by 2N (footprint) or
// 2(N + 1) (EXT), rounded into filter.probe_step. A saturated squared length is +∞ (N = the
// cap, λ at its top clamp); a zero footprint is one probe at λ = −∞. Combinational.
// Input word: as lod_unit's. Output word: lambda (L_W), level (6), frac (L_W), probes (7),
// half_step[0], half_step[1] (STEP_W each).
`timescale 1ns/1ps
module aniso_unit #(
    parameter UV_W = 55,           // the fragment's and the LOD's parameters, as lod_unit's
    parameter D_W = 55,
    parameter D_F = 40,
    parameter TEX_W = 256,
    parameter TEX_H = 256,
    parameter LEVELS = 9,
    parameter T_W = 49,
    parameter T_F = 24,
    parameter T_R = 2,
    parameter SQ_W = 62,
    parameter SQ_F = 16,
    parameter SQ_R = 2,
    parameter LUT_BITS = 6,
    parameter INTERP = 1,
    parameter OUT_F = 16,
    parameter L_W = 16,
    parameter L_F = 8,
    parameter L_R = 2,
    parameter signed [63:0] BIAS = 0,
    parameter signed [63:0] MIN_LOD = 0,
    parameter signed [63:0] MAX_LOD = 256000,
    parameter EXT = 0,             // filter.kind: 0 footprint, 1 ext
    parameter MINOR_SHORTER = 0,   // filter.minor_axis: 0 height, 1 shorter
    parameter MAX_PROBES = 16,     // filter.max_probes
    parameter STEP_W = 55,         // filter.probe_step bits (signed), fraction bits, rounding
    parameter STEP_F = 40,
    parameter STEP_R = 2,
    parameter LOG2_TABLE = "aniso.log2.hex"
) (
    input  wire [2*UV_W + 4*D_W - 1:0]        fragment,
    output wire [2*L_W + 13 + 2*STEP_W - 1:0] selection
);
    localparam LG_W = OUT_F + 10;
    localparam XW = (SQ_W + 16 > D_W + STEP_F + 16) ? 136 + SQ_W : 136 + D_W + STEP_F;
`include "fixed_functions.vh"

    // The derivatives, for the half step (lod_lengths reads them from the word too).
    wire signed [D_W-1:0] dudx = fragment[2*UV_W +: D_W];
    wire signed [D_W-1:0] dudy = fragment[2*UV_W + D_W +: D_W];
    wire signed [D_W-1:0] dvdx = fragment[2*UV_W + 2*D_W +: D_W];
    wire signed [D_W-1:0] dvdy = fragment[2*UV_W + 3*D_W +: D_W];

    wire [SQ_W-1:0] sx, sy, det;
    wire inf_x, inf_y, inf_det;
    lod_lengths #(.UV_W(UV_W), .D_W(D_W), .D_F(D_F), .TEX_W(TEX_W), .TEX_H(TEX_H), .T_W(T_W),
                  .T_F(T_F), .T_R(T_R), .SQ_W(SQ_W), .SQ_F(SQ_F), .SQ_R(SQ_R)) lengths (
        .fragment(fragment), .sx(sx), .sy(sy), .det(det),
        .inf_x(inf_x), .inf_y(inf_y), .inf_det(inf_det));

    // The major axis: a saturated length is the longer one.
    wire x_major = inf_x ? 1'b1 : inf_y ? 1'b0 : (sx >= sy);
    wire [SQ_W-1:0] pmax2 = x_major ? sx : sy;
    wire [SQ_W-1:0] pmin2 = x_major ? sy : sx;
    wire pmax_inf = x_major ? inf_x : inf_y;
    wire pmin_inf = x_major ? inf_y : inf_x;

    // The probe count: a saturated minor measure stands for a huge one (the model's
    // i128::MAX / 128 and / 8192, which keep N·d and N²·m within 127 bits).
    wire signed [XW-1:0] one = 1;
    reg signed [XW-1:0] p, d, m, n;
    integer k;
    always @* begin
        p = pmax2;
        d = inf_det ? (one <<< 120) - 1 : det;
        m = pmin_inf ? (one <<< 114) - 1 : pmin2;
        if (pmax_inf)
            n = MAX_PROBES;
        else if (pmax2 == 0)
            n = 1;
        else begin
            n = 1;
            for (k = 0; k < 64; k = k + 1)
                if (n < MAX_PROBES && !(MINOR_SHORTER ? n * n * m >= p : n * d >= p))
                    n = EXT ? n + 1 : n * 2;
            if (n > MAX_PROBES) n = MAX_PROBES;
        end
    end
    wire [6:0] probes = n[6:0];

    // λ = ½·log2 Pmax² − log2 N, at OUT_F + 1 fraction bits.
    wire signed [LG_W-1:0] half_log2, log2_n;
    log2_unit #(.IN_W(SQ_W), .IN_F(SQ_F), .LUT_BITS(LUT_BITS), .INTERP(INTERP), .OUT_F(OUT_F),
                .OUT_W(LG_W), .TABLE(LOG2_TABLE)) log2_length (.x(pmax2), .y(half_log2));
    log2_unit #(.IN_W(7), .IN_F(0), .LUT_BITS(LUT_BITS), .INTERP(INTERP), .OUT_F(OUT_F),
                .OUT_W(LG_W), .TABLE(LOG2_TABLE)) log2_count (.x(probes), .y(log2_n));
    reg signed [LG_W-1:0] count_term;
    integer tz, j;
    always @* begin
        if ((probes & (probes - 7'd1)) == 0) begin
            // A power of two: its one set bit's position, exactly.
            tz = 0;
            for (j = 0; j < 7; j = j + 1)
                if (probes[j]) tz = j;
            count_term = tz;
            count_term = count_term <<< (OUT_F + 1);
        end else begin
            count_term = log2_n <<< 1;
        end
    end
    wire signed [LG_W-1:0] lambda_unclamped = half_log2 - count_term;
    wire pos_inf = pmax_inf;
    wire neg_inf = !pmax_inf && pmax2 == 0;

    wire [L_W-1:0] lambda, frac;
    wire [5:0] level;
    lod_finish #(.LAMBDA_W(LG_W), .UNIT_F(OUT_F + 1), .LEVELS(LEVELS), .L_W(L_W), .L_F(L_F),
                 .L_R(L_R), .BIAS(BIAS), .MIN_LOD(MIN_LOD), .MAX_LOD(MAX_LOD)) finish (
        .unclamped(lambda_unclamped), .pos_inf(pos_inf), .neg_inf(neg_inf),
        .lambda(lambda), .level(level), .frac(frac));

    // The half step: the major vector over 2N or 2(N + 1), rounded into probe_step.
    reg signed [XW-1:0] div, num, step_u, step_v;
    always @* begin
        div = EXT ? 2 * (n + 1) : 2 * n;
        num = x_major ? dudx : dudy;
        if (STEP_F >= D_F)
            step_u = div_round(num <<< (STEP_F - D_F), div, STEP_R);
        else
            step_u = div_round(num, div <<< (D_F - STEP_F), STEP_R);
        num = x_major ? dvdx : dvdy;
        if (STEP_F >= D_F)
            step_v = div_round(num <<< (STEP_F - D_F), div, STEP_R);
        else
            step_v = div_round(num, div <<< (D_F - STEP_F), STEP_R);
        step_u = saturate(step_u, STEP_W - 1, 1);
        step_v = saturate(step_v, STEP_W - 1, 1);
    end

    assign selection = {step_v[STEP_W-1:0], step_u[STEP_W-1:0], probes, frac, level, lambda};
endmodule
