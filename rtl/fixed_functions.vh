// fixed_functions.vh: the model's fixed-point operations on one working width XW (the including
// module defines the localparam XW before including this file). Each is the function of the
// same name in texsim's models/src/fixed: the roundings 0 truncate (towards −∞), 1 half-up,
// 2 half-even; saturation of a format of `mag` magnitude bits.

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

// x at `from` fraction bits into a format of `to` fraction bits: a rounded right shift or an
// exact left shift.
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

// Saturate to a format of `mag` magnitude bits: −2^mag ..= 2^mag − 1 signed, 0 ..= 2^mag − 1
// unsigned.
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

// num / den (den > 0) rounded: the floor quotient, then up by the rounding's rule on the
// remainder r against den − r (fixed::div_round).
function automatic signed [XW-1:0] div_round;
    input signed [XW-1:0] num;
    input signed [XW-1:0] den;
    input integer mode;
    reg signed [XW-1:0] q, r, rest;
    begin
        q = num / den;          // towards zero
        r = num - q * den;
        if (r < 0) begin
            q = q - 1;
            r = r + den;
        end
        rest = den - r;
        case (mode)
            0: div_round = q;
            1: div_round = q + ((r >= rest) ? 1 : 0);
            default: div_round = q + (((r > rest) || (r == rest && q[0])) ? 1 : 0);
        endcase
    end
endfunction
