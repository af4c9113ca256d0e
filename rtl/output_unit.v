// output_unit: the texsim `output` stage. The filtered colour (four channels in the model's
// sampler.color format) rounded to integer levels with output.rounding, each clamped to 0..255;
// on an sRGB target (output.encoding = "srgb") R, G and B are encoded by srgb_encoder instead
// (alpha stays linear). Input word: color[0] at bit 0, each channel CH_W bits; output word:
// rgba[0] at bit 0.
`timescale 1ns/1ps
module output_unit #(
    parameter CH_W = 16,      // bits per channel (sampler.color int + frac + sign)
    parameter F = 8,          // sampler.color.frac_bits
    parameter SIGNED = 0,     // sampler.color.signed
    parameter ROUNDING = 2,   // output.rounding: 0 truncate, 1 half-up, 2 half-even
    parameter ENCODING = 0,   // output.encoding: 0 linear, 1 srgb
    parameter SRGB_F = 8,     // the sRGB thresholds' fraction bits (vectors.json: roms)
    parameter SRGB_TABLE = "output.srgb.hex"
) (
    input  wire [4*CH_W-1:0] color,
    output wire [31:0]       rgba
);
    genvar c;
    generate
        for (c = 0; c < 4; c = c + 1) begin : channel
            wire [CH_W-1:0] raw = color[c*CH_W +: CH_W];
            // One bit more than the channel, so an unsigned channel stays non-negative.
            wire signed [CH_W:0] x = SIGNED ? {raw[CH_W-1], raw} : {1'b0, raw};
            wire signed [CH_W:0] r;
            round_shift #(.W(CH_W + 1), .F(F), .ROUNDING(ROUNDING)) round (.x(x), .y(r));
            if (ENCODING == 1 && c < 3) begin : srgb
                srgb_encoder #(.W(CH_W + 1), .F(F), .TF(SRGB_F), .TABLE(SRGB_TABLE)) encode (
                    .level(x), .code(rgba[c*8 +: 8]));
            end else begin : linear
                assign rgba[c*8 +: 8] = (r < 0) ? 8'd0 : (r > 255) ? 8'd255 : r[7:0];
            end
        end
    endgenerate
endmodule
