// display_unit: the texsim `display` stage. A shaded pixel's linear radiance (three channels in
// the model's effects.radiance format) times 255, rounded half-even, clamped to 0..255; alpha is
// 255. On an sRGB target (output.encoding = "srgb") radiance × 255 is encoded by srgb_encoder
// instead of rounded. Input word: radiance[0] at bit 0, each channel CH_W bits; output word:
// rgba[0] at bit 0.
`timescale 1ns/1ps
module display_unit #(
    parameter CH_W = 22,      // bits per channel (effects.radiance int + frac + sign)
    parameter F = 16,         // effects.radiance.frac_bits
    parameter SIGNED = 1,     // effects.radiance.signed
    parameter ENCODING = 0,   // output.encoding: 0 linear, 1 srgb
    parameter SRGB_F = 16,    // the sRGB thresholds' fraction bits (vectors.json: roms)
    parameter SRGB_TABLE = "display.srgb.hex"
) (
    input  wire [3*CH_W-1:0] radiance,
    output wire [31:0]       rgba
);
    localparam P = CH_W + 9;  // x · 255 with room for the sign
    genvar c;
    generate
        for (c = 0; c < 3; c = c + 1) begin : channel
            wire [CH_W-1:0] raw = radiance[c*CH_W +: CH_W];
            wire signed [P-1:0] x = SIGNED ? {{9{raw[CH_W-1]}}, raw} : {9'd0, raw};
            wire signed [P-1:0] scaled = x * $signed(10'sd255);
            wire signed [P-1:0] r;
            round_shift #(.W(P), .F(F), .ROUNDING(2)) round (.x(scaled), .y(r));
            if (ENCODING == 1) begin : srgb
                srgb_encoder #(.W(P), .F(F), .TF(SRGB_F), .TABLE(SRGB_TABLE)) encode (
                    .level(scaled), .code(rgba[c*8 +: 8]));
            end else begin : linear
                assign rgba[c*8 +: 8] = (r < 0) ? 8'd0 : (r > 255) ? 8'd255 : r[7:0];
            end
        end
    endgenerate
    assign rgba[31:24] = 8'd255;
endmodule
