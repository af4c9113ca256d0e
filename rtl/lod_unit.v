// lod_unit: the texsim `lod` stage (models/src/stages/lod.rs), isotropic MIP-level selection.
// λ = ½·log2(max(|dX|², |dY|²)) + bias, clamped to [max(min_lod, 0), min(max_lod, levels − 1)],
// rounded into lod.lambda and split into level and weight:
//   1. the four derivatives times the texture's width or height, rounded into lod.deriv_texels;
//   2. the two squared axis lengths, rounded into lod.deriv_sq (a saturated one stands for +∞);
//   3. the longer one's log2 (log2 unit: leading one, a 48-bit mantissa fraction, the table of
//      log2(1 + i/2^k) at OUT_F + 4 fraction bits read from the ROM file `texsim vectors` writes,
//      lod.log2.hex, interpolated or nearest, rounded half-even to OUT_F bits);
//   4. bias, clamps (a zero footprint is −∞, a saturated one +∞), λ's rounding, the split.
// Every rounding is the model's (0 truncate, 1 half-up, 2 half-even); the formats saturate (a
// model whose lod formats wrap is not modelled here). The texture's size and level count are
// the testbench's state, as docs/rtl.md says. Combinational; the arithmetic is written at one
// generous width (XW bits: the widest product's) for clarity, which synthesis trims to what the formats need.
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
    input  wire [2*UV_W + 4*D_W - 1:0]      fragment,
    output wire [2*L_W + 13 + 2*STEP_W - 1:0] selection
);
    // The working width of every intermediate: the squared lengths' sums and the derivatives
    // times a 32-bit size, with room for the sign.
    localparam XW = (2 * T_W + 4 > D_W + 36) ? 2 * T_W + 4 : D_W + 36;
    localparam MB = 48;            // the log2 unit's mantissa fraction bits
    localparam G = OUT_F + 4;      // the table's fraction bits
    localparam REST = MB - LUT_BITS;
    localparam UNIT_F = OUT_F + 1; // ½·log2 at OUT_F + 1 fraction bits
    localparam WIDE = (UNIT_F > L_F) ? UNIT_F : L_F;

    reg [G:0] log2_rom [0:(1 << LUT_BITS)];
    initial $readmemh(LOG2_TABLE, log2_rom);

    // floor(x / 2^s) plus the rounding's increment (s ≥ 0).
    function automatic signed [XW-1:0] round_right;
        input signed [XW-1:0] x;
        input integer s;
        input integer mode;
        reg signed [XW-1:0] fl;
        reg [XW-1:0] rem, half, one;
        begin
            if (s == 0) begin
                round_right = x;
            end else begin
                one = 1;
                fl = x >>> s;
                rem = x & ((one << s) - 1);
                half = one << (s - 1);
                case (mode)
                    0: round_right = fl;
                    1: round_right = fl + ((rem >= half) ? 1 : 0);
                    default: round_right = fl + (((rem > half) || (rem == half && fl[0])) ? 1 : 0);
                endcase
            end
        end
    endfunction

    // Requantize x at `from` fraction bits into a format of `to` fraction bits: rounded right
    // shift or exact left shift.
    function automatic signed [XW-1:0] requantize;
        input signed [XW-1:0] x;
        input integer from;
        input integer to;
        input integer mode;
        begin
            if (from >= to)
                requantize = round_right(x, from - to, mode);
            else
                requantize = x <<< (to - from);
        end
    endfunction

    // Saturate to a format with `mag` magnitude bits (signed: −2^mag ..= 2^mag − 1).
    function automatic signed [XW-1:0] saturate;
        input signed [XW-1:0] x;
        input integer mag;
        input integer signed_fmt;
        reg signed [XW-1:0] one, lo, hi;
        begin
            one = 1;
            hi = (one <<< mag) - 1;
            lo = signed_fmt ? -(one <<< mag) : 0;
            saturate = (x > hi) ? hi : (x < lo) ? lo : x;
        end
    endfunction

    wire signed [D_W-1:0] dudx = fragment[2*UV_W +: D_W];
    wire signed [D_W-1:0] dudy = fragment[2*UV_W + D_W +: D_W];
    wire signed [D_W-1:0] dvdx = fragment[2*UV_W + 2*D_W +: D_W];
    wire signed [D_W-1:0] dvdy = fragment[2*UV_W + 3*D_W +: D_W];

    wire signed [XW-1:0] one = 1;
    reg signed [XW-1:0] ux, vx, uy, vy, sx, sy, sq_max, rest, t;
    reg signed [XW-1:0] a, b, interp, int_part, total, lg, bias, clamped, lo, hi, top, lam;
    reg signed [XW-1:0] level_v, frac_v;
    reg [XW-1:0] m;
    reg inf_x, inf_y, pos_inf, neg_inf;
    reg [LUT_BITS-1:0] idx;
    integer p, i;

    // The table's two entries around the mantissa, read outside the blocks so that they
    // follow the index, not every word of the ROM.
    wire [G:0] entry_a = log2_rom[idx];
    wire [G:0] entry_b = log2_rom[idx + 1];

    // 1.-3.: the squared lengths and the table index.
    always @* begin
        // 1. Derivatives in level-0 texels (each product formed at the working width first).
        t = $signed(dudx); t = t * TEX_W;
        ux = saturate(requantize(t, D_F, T_F, T_R), T_W - 1, 1);
        t = $signed(dvdx); t = t * TEX_H;
        vx = saturate(requantize(t, D_F, T_F, T_R), T_W - 1, 1);
        t = $signed(dudy); t = t * TEX_W;
        uy = saturate(requantize(t, D_F, T_F, T_R), T_W - 1, 1);
        t = $signed(dvdy); t = t * TEX_H;
        vy = saturate(requantize(t, D_F, T_F, T_R), T_W - 1, 1);
        // 2. Squared lengths; one beyond the format is +∞.
        t = ux * ux + vx * vx;
        sx = requantize(t, 2 * T_F, SQ_F, SQ_R);
        t = uy * uy + vy * vy;
        sy = requantize(t, 2 * T_F, SQ_F, SQ_R);
        inf_x = sx > (one <<< SQ_W) - 1;
        inf_y = sy > (one <<< SQ_W) - 1;
        pos_inf = inf_x || inf_y;
        sq_max = (sx > sy) ? sx : sy;
        neg_inf = !pos_inf && sq_max == 0;
        // 3. log2 of the longer squared length.
        p = 0;
        for (i = 0; i < SQ_W; i = i + 1)
            if (sq_max[i]) p = i;
        m = (p >= MB) ? (sq_max >> (p - MB)) : (sq_max << (MB - p));
        idx = (m >> REST) & ((1 << LUT_BITS) - 1);
        rest = m & ((one << REST) - 1);
    end

    // 3.-4.: the interpolation, λ and the split.
    always @* begin
        a = entry_a;
        b = entry_b;
        if (INTERP != 0)
            interp = a + (((b - a) * rest) >>> REST);
        else
            interp = rest[REST-1] ? b : a;
        int_part = p - SQ_F;
        total = (int_part <<< G) + interp;
        lg = round_right(total, 4, 2);
        // 4. Bias, clamps, λ's rounding and the split (lg is ½·log2 at UNIT_F bits).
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
            bias = BIAS;
            clamped = (lg <<< (WIDE - UNIT_F)) + (bias <<< (WIDE - L_F));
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

    assign selection = {{(2*STEP_W){1'b0}}, 7'd1, frac_v[L_W-1:0], level_v[5:0], lam[L_W-1:0]};
endmodule
