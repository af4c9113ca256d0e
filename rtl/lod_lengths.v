// lod_lengths: the first steps of texsim's LOD and anisotropic selection (lod.rs,
// `texel_derivs` and `squared`): the four derivatives times the texture's width or height,
// rounded into lod.deriv_texels and saturated (the derivatives read from the fragment word:
// u, v, dudx, dudy, dvdx, dvdy, u at bit 0); the squared lengths |dX|², |dY|² and the
// parallelogram's |det|, rounded into lod.deriv_sq. A squared value beyond deriv_sq stands for
// +∞ (its flag is set; the value is then not used). Combinational.
`timescale 1ns/1ps
module lod_lengths #(
    parameter UV_W = 55,           // interp.uv bits, sign included
    parameter D_W = 55,            // interp.deriv bits, sign included
    parameter D_F = 40,            // interp.deriv fraction bits
    parameter TEX_W = 256,         // the texture's level-0 width and height
    parameter TEX_H = 256,
    parameter T_W = 49,            // lod.deriv_texels bits (signed), fraction bits, rounding
    parameter T_F = 24,
    parameter T_R = 2,
    parameter SQ_W = 62,           // lod.deriv_sq bits (unsigned), fraction bits, rounding
    parameter SQ_F = 16,
    parameter SQ_R = 2
) (
    input  wire [2*UV_W + 4*D_W - 1:0] fragment,
    output reg         [SQ_W-1:0] sx, sy, det,
    output reg                    inf_x, inf_y, inf_det
);
    // The working width: the squared lengths' sums and the derivatives times a 32-bit size,
    // with room for the sign.
    localparam XW = (2 * T_W + 4 > D_W + 36) ? 2 * T_W + 4 : D_W + 36;
`include "fixed_functions.vh"

    wire signed [D_W-1:0] dudx = fragment[2*UV_W +: D_W];
    wire signed [D_W-1:0] dudy = fragment[2*UV_W + D_W +: D_W];
    wire signed [D_W-1:0] dvdx = fragment[2*UV_W + 2*D_W +: D_W];
    wire signed [D_W-1:0] dvdy = fragment[2*UV_W + 3*D_W +: D_W];
    wire signed [XW-1:0] one = 1;
    wire signed [XW-1:0] sq_max = (one <<< SQ_W) - 1;
    reg signed [XW-1:0] ux, vx, uy, vy, t, q;

    always @* begin
        // Derivatives in level-0 texels (each product formed at the working width first).
        t = dudx; t = t * TEX_W;
        ux = saturate(requantize(t, D_F, T_F, T_R), T_W - 1, 1);
        t = dvdx; t = t * TEX_H;
        vx = saturate(requantize(t, D_F, T_F, T_R), T_W - 1, 1);
        t = dudy; t = t * TEX_W;
        uy = saturate(requantize(t, D_F, T_F, T_R), T_W - 1, 1);
        t = dvdy; t = t * TEX_H;
        vy = saturate(requantize(t, D_F, T_F, T_R), T_W - 1, 1);
        t = ux * ux + vx * vx;
        q = requantize(t, 2 * T_F, SQ_F, SQ_R);
        inf_x = q > sq_max;
        sx = q[SQ_W-1:0];
        t = uy * uy + vy * vy;
        q = requantize(t, 2 * T_F, SQ_F, SQ_R);
        inf_y = q > sq_max;
        sy = q[SQ_W-1:0];
        t = ux * vy - uy * vx;
        if (t < 0) t = -t;
        q = requantize(t, 2 * T_F, SQ_F, SQ_R);
        inf_det = q > sq_max;
        det = q[SQ_W-1:0];
    end
endmodule
