// srgb_encoder: texsim's sRGB encoder (models/src/stages/output.rs, SrgbEncoder). A linear level
// (0..255 texel units, two's complement, F fraction bits) becomes the sRGB code that rounds its
// encoded value to nearest: a level at or below zero is code 0; otherwise the level is cut to
// TF = min(F, 16) fraction bits (truncated, as the model does) and the code is the count of the
// 255 thresholds at or below it, found by a binary search of eight comparisons. The thresholds
// are the model's table, a ROM of 255 words of 8 + TF bits that `texsim vectors` writes beside
// the stage's vectors (STAGE.srgb.hex, `$readmemh` layout). Combinational.
`timescale 1ns/1ps
module srgb_encoder #(
    parameter W = 17,                   // bits of the level, sign included
    parameter F = 8,                    // fraction bits of the level
    parameter TF = 8,                   // fraction bits of the thresholds: min(F, 16)
    parameter TABLE = "output.srgb.hex" // the threshold ROM's contents
) (
    input  wire signed [W-1:0] level,
    output reg         [7:0]   code
);
    localparam TW = 8 + TF;
    reg [TW-1:0] thresholds [0:254];
    initial $readmemh(TABLE, thresholds);

    // Positive here whenever it is used, so compared as unsigned (both zero-extended).
    wire [W-1:0] cut = $unsigned(level >>> (F - TF));
    reg  [7:0]   next;
    integer b;
    always @* begin
        code = 8'd0;
        if (level > 0)
            // Code c has c thresholds at or below the level: set each bit from the top while
            // the threshold below the candidate code still lies at or below the level.
            for (b = 7; b >= 0; b = b - 1) begin
                next = code | (8'd1 << b);
                if (thresholds[next - 8'd1] <= cut)
                    code = next;
            end
    end
endmodule
