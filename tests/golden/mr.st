(* ======================================================================================
   TYPE: the data types of mr shared across function blocks
   SatFlags is passed by reference (VAR_IN_OUT) from the controller FB to every block
   FB; a named type makes the argument and the parameter the same type by name.
   ====================================================================================== *)
TYPE
    MR_SatFlags : ARRAY[0..1] OF BOOL; (* one latched overflow flag per saturation site *)
END_TYPE

(* ======================================================================================
   FUNCTION_BLOCK MR_Fast: block Fast
   Program: mr, target s7-1200, profile fixed point, DINT only
   Generator: tmv-ftc codegen golden; gain hash (none)
   Generated from the fixed-point IR; do not edit by hand, regenerate.
   ====================================================================================== *)
FUNCTION_BLOCK MR_Fast
VAR_INPUT
    X_sat : DINT; (* from process image input (saturated); Q16, [-10, 10] *)
END_VAR
VAR_OUTPUT
    y : DINT; (* Q24, [-99.9993896, 99.9993896] *)
END_VAR
VAR
    acc : DINT := 0; (* state; Q23, [-100, 100] *)
END_VAR
VAR_TEMP
    y_prod : DINT; (* Q24, [-89.9993896, 89.9993896] *)
    acc_next : DINT; (* Q23, [-99.9993896, 99.9993896] *)
END_VAR
    (* y = (s * p.const(0.9) + x).clamp(-100.0, 100.0) [tests/test_multirate.py:36; docs/firmware.md] *)
    y_prod := (acc / 16384) * 29491;
    y := y_prod + (X_sat * 256);
    (* s.next(y) [tests/test_multirate.py:37; docs/firmware.md] *)
    acc_next := (y / 2);
    (* state update (the values for the next scan) *)
    acc := acc_next;
END_FUNCTION_BLOCK

(* ======================================================================================
   FUNCTION_BLOCK MR_Slow: block Slow
   Program: mr, target s7-1200, profile fixed point, DINT only
   Generator: tmv-ftc codegen golden; gain hash (none)
   Generated from the fixed-point IR; do not edit by hand, regenerate.
   ====================================================================================== *)
FUNCTION_BLOCK MR_Slow
VAR_INPUT
    y : DINT; (* from block Fast; Q24, [-99.9993896, 99.9993896] *)
END_VAR
VAR_OUTPUT
    z : DINT := 0; (* Q24, [-74.9998474, 74.9998474]; held between the block's slots *)
    w : DINT := 25165824; (* Q24, [-73.4998474, 76.4998474]; held between the block's slots *)
    runs_next : DINT := 0; (* Q0, [0, 1000]; held between the block's slots *)
END_VAR
VAR_IN_OUT
    SatFlags : MR_SatFlags; (* overflow flags of the saturation sites (latched) *)
END_VAR
VAR
    slow_acc : DINT := 0; (* state; Q23, [-100, 100] *)
    runs_state : DINT := 0; (* state; Q0, [0, 1000] *)
END_VAR
VAR_TEMP
    z_prod : DINT; (* Q25, [-50, 50] *)
    slow_acc_next : DINT; (* Q23, [-74.9998474, 74.9998474] *)
    n_next_sum : DINT; (* Q0, [1, 1001] *)
END_VAR
    (* z = (t * p.const(0.5) + y * p.const(0.25)).clamp(-100.0, 100.0) [tests/test_multirate.py:40; docs/firmware.md] *)
    z_prod := slow_acc * 2;
    z := (z_prod / 2) + (y / 4);
    (* t.next(z) [tests/test_multirate.py:41; docs/firmware.md] *)
    slow_acc_next := (z / 2);
    (* w = p.initial_hold(z + p.const(1.5), 1.5) [tests/test_multirate.py:42; docs/firmware.md] *)
    w := z + 25165824;
    (* n_next = (n + p.const(1.0, frac=0)).clamp(0.0, 1000.0, frac=0) [tests/test_multirate.py:44; docs/firmware.md] *)
    n_next_sum := runs_state + 1;
    runs_next := n_next_sum;
    IF runs_next > 1000 THEN
        runs_next := 1000;
        SatFlags[1] := TRUE;
    ELSIF runs_next < 0 THEN
        runs_next := 0;
        SatFlags[1] := TRUE;
    END_IF;
    (* state update (the values for the next scan) *)
    slow_acc := slow_acc_next;
    runs_state := runs_next;
END_FUNCTION_BLOCK

(* ======================================================================================
   FUNCTION_BLOCK MR_Slow2: block Slow2
   Program: mr, target s7-1200, profile fixed point, DINT only
   Generator: tmv-ftc codegen golden; gain hash (none)
   Generated from the fixed-point IR; do not edit by hand, regenerate.
   ====================================================================================== *)
FUNCTION_BLOCK MR_Slow2
VAR_INPUT
    w : DINT; (* from block Slow; Q24, [-73.4998474, 76.4998474] *)
END_VAR
VAR_OUTPUT
    v : DINT := 0; (* Q24, [-68.3749619, 69.1249619]; held between the block's slots *)
END_VAR
VAR
    u : DINT := 0; (* state; Q23, [-100, 100] *)
END_VAR
VAR_TEMP
    v_prod : DINT; (* Q25, [-50, 50] *)
    u_next : DINT; (* Q23, [-68.3749619, 69.1249619] *)
END_VAR
    (* v = (u * p.const(0.5) + w * p.const(0.25)).clamp(-100.0, 100.0) [tests/test_multirate.py:49; docs/firmware.md] *)
    v_prod := u * 2;
    v := (v_prod / 2) + (w / 4);
    (* u.next(v) [tests/test_multirate.py:50; docs/firmware.md] *)
    u_next := (v / 2);
    (* state update (the values for the next scan) *)
    u := u_next;
END_FUNCTION_BLOCK

(* ======================================================================================
   FUNCTION_BLOCK MR_Controller: controller mr, the process image interface
   Program: mr, target s7-1200, profile fixed point, DINT only
   Generator: tmv-ftc codegen golden; gain hash (none)
   Generated from the fixed-point IR; do not edit by hand, regenerate.
   ====================================================================================== *)
FUNCTION_BLOCK MR_Controller
VAR_INPUT
    X : DINT; (* raw = value * 2**16; declared [-10, 10] *)
    EN_in : BOOL;
END_VAR
VAR_OUTPUT
    OUT : DINT; (* raw = value * 2**23 *)
    OUT2 : DINT; (* raw = value * 2**24 *)
    OUT3 : DINT; (* raw = value * 2**24 *)
    RUNS : DINT; (* raw = value * 2**0 *)
    SatFlags : MR_SatFlags; (* overflow flag of each saturation site (latched) *)
    OVERFLOW : BOOL; (* OR of SatFlags *)
END_VAR
VAR
    slot_40ms : DINT := 0; (* state; scan counter modulo 4 (a 40 ms frame of 4 slots); Q0, [0, 3] *)
    slot_50ms : DINT := 0; (* state; scan counter modulo 5 (a 50 ms frame of 5 slots); Q0, [0, 4] *)
    fbFast : MR_Fast; (* block Fast *)
    fbSlow : MR_Slow; (* block Slow *)
    fbSlow2 : MR_Slow2; (* block Slow2 *)
END_VAR
VAR_TEMP
    X_sat : DINT; (* Q16, [-10, 10] *)
    slot_40ms_wraps : BOOL;
    slot_40ms_plus_1 : DINT; (* Q0, [1, 4] *)
    slot_40ms_sel : DINT; (* Q0, [0, 4] *)
    slot_40ms_next : DINT; (* Q0, [0, 3] *)
    slot_40ms_is_1 : BOOL;
    slot_50ms_wraps : BOOL;
    slot_50ms_plus_1 : DINT; (* Q0, [1, 5] *)
    slot_50ms_sel : DINT; (* Q0, [0, 5] *)
    slot_50ms_next : DINT; (* Q0, [0, 4] *)
    slot_50ms_is_3 : BOOL;
    run_Slow2 : BOOL;
    q_2 : DINT; (* Q24, [-74.9998474, 74.9998474] *)
    rated : DINT; (* Q23, [-173.499237, 176.499237] *)
    SiteIndex : INT; (* loop index *)
END_VAR
    (* input stage: every numeric input saturates to its declared range *)
    (* x = p.input("X", -10.0, 10.0, frac=16) [tests/test_multirate.py:32; docs/firmware.md] *)
    X_sat := X;
    IF X_sat > 655360 THEN
        X_sat := 655360;
        SatFlags[0] := TRUE;
    ELSIF X_sat < (-655360) THEN
        X_sat := (-655360);
        SatFlags[0] := TRUE;
    END_IF;
    (* block Fast *)
    fbFast(
        X_sat := X_sat);
    (* with p.block("Slow", period=4, phase=1) as slow: ... [tests/test_multirate.py:38; docs/firmware.md] *)
    slot_40ms_wraps := slot_40ms >= 3;
    slot_40ms_plus_1 := slot_40ms + 1;
    slot_40ms_sel := SEL(slot_40ms_wraps, slot_40ms_plus_1, 0);
    slot_40ms_next := LIMIT(0, slot_40ms_sel, 3);
    slot_40ms_is_1 := slot_40ms = 1;
    (* block Slow *)
    (* slot 1 of 4: runs every 40 ms, at 10 ms into the frame; its outputs hold in between *)
    IF slot_40ms_is_1 THEN
        fbSlow(
            y := fbFast.y,
            SatFlags := SatFlags);
    END_IF;
    (* with p.block("Slow2", period=5, phase=3): ... [tests/test_multirate.py:47; docs/firmware.md] *)
    slot_50ms_wraps := slot_50ms >= 4;
    slot_50ms_plus_1 := slot_50ms + 1;
    slot_50ms_sel := SEL(slot_50ms_wraps, slot_50ms_plus_1, 0);
    slot_50ms_next := LIMIT(0, slot_50ms_sel, 4);
    slot_50ms_is_3 := slot_50ms = 3;
    run_Slow2 := slot_50ms_is_3 AND EN_in;
    (* block Slow2 *)
    (* slot 3 of 5: runs every 50 ms, at 30 ms into the frame; its outputs hold in between *)
    IF run_Slow2 THEN
        fbSlow2(
            w := fbSlow.w);
    END_IF;
    (* q = select(p.ran(slow), z, p.const(0.0)) [tests/test_multirate.py:51; docs/firmware.md] *)
    q_2 := SEL(slot_40ms_is_1, 0, fbSlow.z);
    (* p.output("OUT", w + y) [tests/test_multirate.py:52; docs/firmware.md] *)
    rated := (fbSlow.w / 2) + (fbFast.y / 2);
    (* outputs *)
    OUT := rated;
    OUT2 := fbSlow2.v;
    OUT3 := q_2;
    RUNS := fbSlow.runs_next;
    (* program-level states: the values for the next scan *)
    slot_40ms := slot_40ms_next;
    slot_50ms := slot_50ms_next;
    (* OVERFLOW: any saturation site has limited its value *)
    OVERFLOW := FALSE;
    FOR SiteIndex := 0 TO 1 DO
        OVERFLOW := OVERFLOW OR SatFlags[SiteIndex];
    END_FOR;
END_FUNCTION_BLOCK

(* ======================================================================================
   PROGRAM MR_Main: one scan of controller mr
     Calls the controller once per task cycle; its variables are the process image (assign them AT addresses or from the bus driver).
   Program: mr, target s7-1200, profile fixed point, DINT only
   Generator: tmv-ftc codegen golden; gain hash (none)
   Generated from the fixed-point IR; do not edit by hand, regenerate.
   ====================================================================================== *)
PROGRAM MR_Main
VAR
    Ctrl : MR_Controller; (* the controller *)
    X : DINT; (* process image input: map to the field value *)
    EN_in : BOOL; (* process image input: map to the field value *)
    OUT : DINT; (* process image output *)
    OUT2 : DINT; (* process image output *)
    OUT3 : DINT; (* process image output *)
    RUNS : DINT; (* process image output *)
    OVERFLOW : BOOL; (* a saturation site has limited a value *)
END_VAR
    Ctrl(
        X := X,
        EN_in := EN_in);
    OUT := Ctrl.OUT;
    OUT2 := Ctrl.OUT2;
    OUT3 := Ctrl.OUT3;
    RUNS := Ctrl.RUNS;
    OVERFLOW := Ctrl.OVERFLOW;
END_PROGRAM

(* ======================================================================================
   PROGRAM TB_mr: replay test bench of MR_Controller
     Replays 45 cycles recorded from the Python executor (from power-on) and compares every output and OVERFLOW; fixed point: every output compared bit for bit. Result: Mismatches = 0 when Done.
   Program: mr, target s7-1200, profile fixed point, DINT only
   Generator: tmv-ftc codegen golden; gain hash (none)
   Generated from the fixed-point IR; do not edit by hand, regenerate.
   ====================================================================================== *)
PROGRAM TB_mr
VAR
    Mismatches : DINT := 0; (* outputs that differed from the recording *)
    CyclesRun : DINT := 0; (* cycles replayed so far *)
    Done : BOOL := FALSE; (* TRUE after 45 cycles *)
    FirstMismatch : DINT := -1; (* first cycle with a difference (-1: none) *)
    Ctrl : MR_Controller; (* the controller *)
END_VAR
VAR CONSTANT
    (* input X per cycle *)
    IN_X : ARRAY[0..44] OF DINT := [
        -650000, -597000, -544000, -491000, -438000, -385000, -332000, -279000, -226000, -173000,
        -120000, -67000, -14000, 39000, 92000, 145000, 198000, 251000, 304000, 357000, 410000, 463000,
        516000, 569000, 622000, -625000, -572000, -519000, -466000, -413000, -360000, -307000, -254000,
        -201000, -148000, -95000, -42000, 11000, 64000, 117000, 170000, 223000, 276000, 329000, 382000
    ];
    (* input EN_in per cycle *)
    IN_EN_in : ARRAY[0..44] OF BOOL := [
        TRUE, TRUE, TRUE, FALSE, TRUE, TRUE, TRUE, TRUE, TRUE, TRUE, FALSE, TRUE, TRUE, TRUE, TRUE,
        TRUE, TRUE, FALSE, TRUE, TRUE, TRUE, TRUE, TRUE, TRUE, FALSE, TRUE, TRUE, TRUE, TRUE, TRUE,
        TRUE, FALSE, TRUE, TRUE, TRUE, TRUE, TRUE, TRUE, FALSE, TRUE, TRUE, TRUE, TRUE, TRUE, TRUE
    ];
    (* expected OUT per cycle (Python executor) *)
    EXP_OUT : ARRAY[0..44] OF DINT := [
        -70617088, -176534149, -231032447, -273291980, -304536624, -382118535, -394547921, -398941010,
        -396108804, -416079210, -400905021, -380451942, -355265558, -317897669, -284616005, -247869149,
        -208010993, -123272976, -78106439, -30669096, 18788381, 139476030, 192428191, 246869647,
        302652943, 241381198, 149694749, 73962931, 12593230, -81083219, -117901663, -144250801,
        -161177565, -214380555, -215205233, -209158508, -196933418, -192718899, -169921286, -142626296,
        -111276293, -53960276, -15679889, 25549599, 69433277
    ];
    (* expected OUT2 per cycle (Python executor) *)
    EXP_OUT2 : ARRAY[0..44] OF DINT := [
        0, 0, 0, 0, 0, 0, 0, 0, -40743371, -40743371, -40743371, -40743371, -40743371, -71800344,
        -71800344, -71800344, -71800344, -71800344, -66282350, -66282350, -66282350, -66282350,
        -66282350, -28829861, -28829861, -28829861, -28829861, -28829861, 13964297, 13964297, 13964297,
        13964297, 13964297, -9635344, -9635344, -9635344, -9635344, -9635344, -9635344, -9635344,
        -9635344, -9635344, -9635344, -17058039, -17058039
    ];
    (* expected OUT3 per cycle (Python executor) *)
    EXP_OUT3 : ARRAY[0..44] OF DINT := [
        0, -75646824, 0, 0, 0, -188139308, 0, 0, 0, -246720572, 0, 0, 0, -230880461, 0, 0, 0,
        -146694539, 0, 0, 0, -7920568, 0, 0, 0, 88351087, 0, 0, 0, -2126018, 0, 0, 0, -91635794, 0, 0,
        0, -118775042, 0, 0, 0, -74127292, 0, 0, 0
    ];
    (* expected RUNS per cycle (Python executor) *)
    EXP_RUNS : ARRAY[0..44] OF DINT := [
        0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 6, 6, 6, 6, 7, 7, 7, 7, 8, 8, 8,
        8, 9, 9, 9, 9, 10, 10, 10, 10, 11, 11, 11, 11
    ];
    (* expected OVERFLOW per cycle *)
    EXP_OVERFLOW : ARRAY[0..44] OF BOOL := [
        FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE,
        FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE,
        FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE, FALSE,
        FALSE, FALSE, FALSE, FALSE, FALSE, FALSE
    ];
END_VAR
    (* one recorded cycle per call; 45 cycles *)
    IF NOT Done THEN
        Ctrl(
            X := IN_X[CyclesRun],
            EN_in := IN_EN_in[CyclesRun]);
        IF Ctrl.OUT <> EXP_OUT[CyclesRun] THEN
            Mismatches := Mismatches + 1;
            IF FirstMismatch < 0 THEN
                FirstMismatch := CyclesRun;
            END_IF;
        END_IF;
        IF Ctrl.OUT2 <> EXP_OUT2[CyclesRun] THEN
            Mismatches := Mismatches + 1;
            IF FirstMismatch < 0 THEN
                FirstMismatch := CyclesRun;
            END_IF;
        END_IF;
        IF Ctrl.OUT3 <> EXP_OUT3[CyclesRun] THEN
            Mismatches := Mismatches + 1;
            IF FirstMismatch < 0 THEN
                FirstMismatch := CyclesRun;
            END_IF;
        END_IF;
        IF Ctrl.RUNS <> EXP_RUNS[CyclesRun] THEN
            Mismatches := Mismatches + 1;
            IF FirstMismatch < 0 THEN
                FirstMismatch := CyclesRun;
            END_IF;
        END_IF;
        IF Ctrl.OVERFLOW <> EXP_OVERFLOW[CyclesRun] THEN
            Mismatches := Mismatches + 1;
            IF FirstMismatch < 0 THEN
                FirstMismatch := CyclesRun;
            END_IF;
        END_IF;
        CyclesRun := CyclesRun + 1;
        Done := CyclesRun >= 45;
    END_IF;
END_PROGRAM

(* ======================================================================================
   CONFIGURATION: runs MR_Main every T#10ms (the controller's scan period)
   Strict IEC 61131-3 runtimes (OpenPLC, Beremiz/matiec) load this file as it is.
   ====================================================================================== *)
CONFIGURATION TmvFtc_Config
    RESOURCE TmvFtc_Resource ON PLC
        TASK Cyclic10ms(INTERVAL := T#10ms, PRIORITY := 1);
        PROGRAM MainInstance WITH Cyclic10ms : MR_Main;
        PROGRAM TestBenchInstance WITH Cyclic10ms : TB_mr;
    END_RESOURCE
END_CONFIGURATION
