// round_shift: drop the F fraction bits of a two's-complement value with the model's rounding
// (texsim's fixed::round_shift / Rounder): 0 truncate (towards minus infinity), 1 half-up,
// 2 half-even. Combinational; y = floor(x / 2^F) + increment, at the input's width.
`timescale 1ns/1ps
module round_shift #(
    parameter W = 17,         // bits of x and y, sign included
    parameter F = 8,          // fraction bits dropped
    parameter ROUNDING = 2    // 0 truncate, 1 half-up, 2 half-even
) (
    input  wire signed [W-1:0] x,
    output wire signed [W-1:0] y
);
    generate
        if (F == 0) begin : exact
            assign y = x;
        end else begin : rounded
            localparam [F:0] HALF = 1 << (F - 1);
            wire signed [W-1:0] fl = x >>> F;
            wire [F:0] rem = {1'b0, x[F-1:0]};
            wire inc = (ROUNDING == 0) ? 1'b0
                     : (ROUNDING == 1) ? (rem >= HALF)
                     : ((rem > HALF) || (rem == HALF && fl[0]));
            assign y = fl + {{(W-1){1'b0}}, inc};
        end
    endgenerate
endmodule
