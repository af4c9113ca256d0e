// tb_unit: reads a stage's test vectors (texsim vectors: STAGE.in.hex, STAGE.out.hex, one word
// a line, $readmemh layout), drives the unit with every input word and checks every output word.
// Prints "PASS <n> items" or "FAIL <k> of <n> items" (and the first mismatches).
//   iverilog -DUNIT_OUTPUT -Ptb.IN_W=64 -Ptb.N=100 ... -o sim rtl/*.v rtl/tb/tb_unit.v
//   vvp sim +in=DIR/output.in.hex +out=DIR/output.out.hex
`timescale 1ns/1ps
module tb;
    parameter IN_W = 64;      // input word bits (vectors.json: input.width)
    parameter OUT_W = 32;     // output word bits (vectors.json: output.width)
    parameter N = 1;          // items (vectors.json: items)
    parameter CH_W = 16;      // the unit's parameters, from the fields and the model
    parameter F = 8;
    parameter SIGNED = 0;
    parameter ROUNDING = 2;
    parameter ENCODING = 0;   // output.encoding: 0 linear, 1 srgb (then the ROM below)
    parameter SRGB_F = 8;
    parameter SRGB_TABLE = "output.srgb.hex";
    // The LOD unit's (UNIT_LOD): formats as in lod_unit.v.
    parameter UV_W = 55, D_W = 55, D_F = 40, TEX_W = 256, TEX_H = 256, LEVELS = 9;
    parameter T_W = 49, T_F = 24, T_R = 2, SQ_W = 62, SQ_F = 16, SQ_R = 2;
    parameter LUT_BITS = 6, INTERP = 1, OUT_F = 16, L_W = 16, L_F = 8, L_R = 2;
    parameter signed [63:0] BIAS = 0, MIN_LOD = 0, MAX_LOD = 256000;
    parameter STEP_W = 55;
    // The anisotropic selection's (UNIT_ANISO), besides the LOD unit's.
    parameter EXT = 0, MINOR_SHORTER = 0, MAX_PROBES = 16, STEP_F = 40, STEP_R = 2;
    parameter LOG2_TABLE = "lod.log2.hex";

    reg [IN_W-1:0] inputs [0:N-1];
    reg [OUT_W-1:0] expected [0:N-1];
    reg [IN_W-1:0] word;
    wire [OUT_W-1:0] got;
    reg [8*1024-1:0] in_file, out_file;
    integer i, errors;

`ifdef UNIT_ANISO
    aniso_unit #(.UV_W(UV_W), .D_W(D_W), .D_F(D_F), .TEX_W(TEX_W), .TEX_H(TEX_H),
                 .LEVELS(LEVELS), .T_W(T_W), .T_F(T_F), .T_R(T_R), .SQ_W(SQ_W), .SQ_F(SQ_F),
                 .SQ_R(SQ_R), .LUT_BITS(LUT_BITS), .INTERP(INTERP), .OUT_F(OUT_F), .L_W(L_W),
                 .L_F(L_F), .L_R(L_R), .BIAS(BIAS), .MIN_LOD(MIN_LOD), .MAX_LOD(MAX_LOD),
                 .EXT(EXT), .MINOR_SHORTER(MINOR_SHORTER), .MAX_PROBES(MAX_PROBES),
                 .STEP_W(STEP_W), .STEP_F(STEP_F), .STEP_R(STEP_R), .LOG2_TABLE(LOG2_TABLE))
        dut (.fragment(word), .selection(got));
`elsif UNIT_LOD
    lod_unit #(.UV_W(UV_W), .D_W(D_W), .D_F(D_F), .TEX_W(TEX_W), .TEX_H(TEX_H),
               .LEVELS(LEVELS), .T_W(T_W), .T_F(T_F), .T_R(T_R), .SQ_W(SQ_W), .SQ_F(SQ_F),
               .SQ_R(SQ_R), .LUT_BITS(LUT_BITS), .INTERP(INTERP), .OUT_F(OUT_F), .L_W(L_W),
               .L_F(L_F), .L_R(L_R), .BIAS(BIAS), .MIN_LOD(MIN_LOD), .MAX_LOD(MAX_LOD),
               .STEP_W(STEP_W), .LOG2_TABLE(LOG2_TABLE)) dut (.fragment(word), .selection(got));
`elsif UNIT_DISPLAY
    display_unit #(.CH_W(CH_W), .F(F), .SIGNED(SIGNED), .ENCODING(ENCODING), .SRGB_F(SRGB_F),
                   .SRGB_TABLE(SRGB_TABLE)) dut (.radiance(word), .rgba(got));
`else
    output_unit #(.CH_W(CH_W), .F(F), .SIGNED(SIGNED), .ROUNDING(ROUNDING),
                  .ENCODING(ENCODING), .SRGB_F(SRGB_F), .SRGB_TABLE(SRGB_TABLE)) dut (
        .color(word), .rgba(got));
`endif

    initial begin
        if (!$value$plusargs("in=%s", in_file) || !$value$plusargs("out=%s", out_file)) begin
            $display("FAIL: give +in=STAGE.in.hex +out=STAGE.out.hex");
            $finish;
        end
        $readmemh(in_file, inputs);
        $readmemh(out_file, expected);
        errors = 0;
        for (i = 0; i < N; i = i + 1) begin
            word = inputs[i];
            #1;
            if (got !== expected[i]) begin
                errors = errors + 1;
                if (errors <= 5)
                    $display("MISMATCH line %0d: input %h output %h expected %h",
                             i + 1, word, got, expected[i]);
            end
        end
        if (errors == 0)
            $display("PASS %0d items", N);
        else
            $display("FAIL %0d of %0d items", errors, N);
        $finish;
    end
endmodule
