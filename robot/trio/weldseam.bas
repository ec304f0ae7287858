' weldseam.bas -- executes Cartesian moves that weldseam sends over Modbus TCP
'
' Runs on a Trio Motion Coordinator (MC4xx/MC6xx, Flex-6) whose axes 0..4 form
' the arm's robot FRAME: X, Y, Z of the tool tip in mm, A = torch azimuth and
' B = torch tilt from vertical in degrees. Set the FRAME, UNITS, SPEED limits,
' ACCEL/DECEL, FS_LIMIT/RS_LIMIT and the servo drives up as for any Trio robot
' first; this program only takes targets from the PC.
'
' Register map (VR offsets from vb; the driver's weldseam/robot/trio/registers.py
' is the reference, docs/robot.md has the table):
'   vb+0  CMD_SEQ       vb+1..3 X Y Z mm   vb+4..6 torch axis   vb+7 speed mm/s
'   vb+8  CMD_FLAGS (1 blend, 2 torch axis given)   vb+9 CMD_SEQ_CHECK
'   vb+10 STOP_REQ   vb+11 RESET_REQ   vb+12 PC_HEARTBEAT   vb+13 WATCHDOG_MS
'   vb+20 ACK_SEQ    vb+21 ACK_CODE    vb+22 DONE_SEQ   vb+23 BUFFERED
'   vb+24 STATUS     vb+25 FAULT_CODE  vb+26 HEARTBEAT  vb+27 STOP_ACK  vb+28 RESET_ACK
'   vb+29..31 position mm   vb+32..34 torch axis   vb+35..39 joints deg
'   vb+40 BUFFER_DEPTH      vb+41 PROTOCOL (1)     vb+42 MAGIC (7358.25)
'
' Handshake: the PC writes vb+0..vb+9 in one request, the sequence number first
' and last. A block is taken only when both numbers agree and the number is
' exactly ACK_SEQ + 1, so a repeated or torn write never loads a move twice.
'
' Safety, on the controller's side (the PC checks the same, this does not trust it):
' - every target must lie in the box xmin..xmax, ymin..ymax, zmin..zmax (mm) and
'   within reach; speed at most vmax mm/s; otherwise the block is refused (ACK_CODE
'   3 outside the box, 4 too fast, 1 unreachable, 5 bad value). The box lives here,
'   not in a VR, so no Modbus client can widen it.
' - the communication watchdog is on from the start (wddef ms); the PC may set
'   WATCHDOG_MS within wdmin..wdmax, anything else (0 included) is ignored. No
'   heartbeat change for that long stops the arm (fault 10), and no move is taken
'   without a fresh heartbeat (ACK_CODE 6).
' - vb+20..vb+42 are the program's: it keeps them in variables and rewrites them
'   every scan, so a client writing ACK_SEQ, MAGIC or the acks there changes nothing.

vb = 100                 ' VR base: the driver's vr_base
depth = 8                ' moves kept in the motion buffer
ring = 1000              ' TABLE(ring..ring+ringn-1): sequence numbers of loaded moves
ringn = 64
reach = 780              ' mm: no target farther than this from the shoulder
shz = 300                ' mm: shoulder height above the base
xmin = 150               ' mm: the workspace box of every target (the PC's default box)
xmax = 800
ymin = -450
ymax = 450
zmin = -100
zmax = 500
vmax = 500               ' mm/s: fastest tip speed taken
wddef = 500              ' ms: communication watchdog from power-up
wdmin = 20               ' ms: range the PC may set it to
wdmax = 5000

ETHERNET(2, -1, 7, 1)    ' Modbus TCP: VR() as 32-bit IEEE floats (not kept over power cycles)
BASE(0, 1, 2, 3, 4)
MERGE = ON

ackseq = 0               ' ACK_SEQ: a restarted program starts numbering again; the driver resyncs
ackcode = 0
doneseq = 0
loops = 0
stopack = VR(vb + 10)
resetack = VR(vb + 11)
wd = wddef
VR(vb + 13) = wd
VR(vb + 42) = 7358.25

accepted = 0             ' moves loaded since the last stop (ring index)
fault = 0                ' 0 none, 1 stop requested, 2 motion error, 10 comms watchdog
holdnext = 0             ' last loaded move ends at rest: wait for IDLE before the next one
lasthb = VR(vb + 12)
TICKS = -1               ' no heartbeat seen yet: no motion until the PC sends one
oa = 0                   ' last commanded torch azimuth / tilt, degrees
ob = 0

main:
  loops = (loops + 1) MOD 16777216

  ' -- stop request: a counter, acted on once per change
  IF VR(vb + 10) <> stopack THEN
    GOSUB halt
    IF fault = 0 THEN fault = 1
    stopack = VR(vb + 10)
  ENDIF

  ' -- reset request: clear the fault, the arm stays where it stopped
  IF VR(vb + 11) <> resetack THEN
    GOSUB halt
    DATUM(0)               ' clears MOTION_ERROR on all axes
    fault = 0
    holdnext = 0
    resetack = VR(vb + 11)
  ENDIF

  ' -- the PC may tune the watchdog within wdmin..wdmax; 0 (off) or anything else is ignored
  IF VR(vb + 13) >= wdmin AND VR(vb + 13) <= wdmax THEN wd = VR(vb + 13)

  ' -- the controller's own motion errors (following error, limits, frame range)
  IF MOTION_ERROR <> 0 AND fault = 0 THEN
    GOSUB halt
    fault = 2
  ENDIF

  ' -- communication watchdog: TICKS counts down once per servo period (1 ms at SERVO_PERIOD 1000)
  IF VR(vb + 12) <> lasthb THEN
    lasthb = VR(vb + 12)
    TICKS = wd
  ELSE
    IF TICKS < 0 AND IDLE = FALSE AND fault = 0 THEN
      GOSUB halt
      fault = 10
    ENDIF
  ENDIF

  ' -- command block
  seq = VR(vb + 0)
  IF seq = VR(vb + 9) AND seq = ackseq + 1 THEN
    IF fault <> 0 THEN
      code = 2
      GOSUB ack
    ELSE
      GOSUB outstanding
      IF nout < depth AND (holdnext = 0 OR IDLE = TRUE) THEN GOSUB take
    ENDIF
  ENDIF

  GOSUB publish
  GOTO main

' load the move in the command block, or refuse it
take:
  x = VR(vb + 1)
  y = VR(vb + 2)
  z = VR(vb + 3)
  sp = VR(vb + 7)
  flags = VR(vb + 8)
  code = 0
  r = SQR(x * x + y * y + (z - shz) * (z - shz))
  IF sp <= 0 THEN
    code = 5
  ELSEIF TICKS < 0 THEN
    code = 6
  ELSEIF x < xmin OR x > xmax OR y < ymin OR y > ymax OR z < zmin OR z > zmax THEN
    code = 3
  ELSEIF sp > vmax THEN
    code = 4
  ELSEIF r > reach THEN
    code = 1
  ENDIF
  IF code = 0 THEN
    IF (flags AND 2) = 2 THEN
      dx = VR(vb + 4)
      dy = VR(vb + 5)
      dz = VR(vb + 6)
      oa = ATAN2(dy, dx) * 180 / PI
      ob = ACOS(-dz) * 180 / PI
    ENDIF
    SPEED = sp
    MOVEABS(x, y, z, oa, ob)
    accepted = accepted + 1
    TABLE(ring + (accepted MOD ringn), seq)
    IF (flags AND 1) = 1 THEN
      holdnext = 0
    ELSE
      holdnext = 1
    ENDIF
  ENDIF
  GOSUB ack
  RETURN

ack:
  ackcode = code
  ackseq = seq
  VR(vb + 21) = ackcode
  VR(vb + 20) = ackseq     ' last: the PC polls ACK_SEQ, then reads ACK_CODE
  RETURN

' stop with the fast deceleration, forget the moves that did not complete
halt:
  GOSUB outstanding
  accepted = accepted - nout
  RAPIDSTOP
  WAIT IDLE
  RETURN

' moves loaded but not finished (the executing one included)
outstanding:
  nout = MOVES_BUFFERED AXIS(0)
  IF IDLE AXIS(0) = FALSE THEN nout = nout + 1
  RETURN

publish:
  ' everything the program owns, every scan: a client's write there never sticks
  VR(vb + 21) = ackcode
  VR(vb + 20) = ackseq
  VR(vb + 26) = loops
  VR(vb + 27) = stopack
  VR(vb + 28) = resetack
  VR(vb + 40) = depth
  VR(vb + 41) = 1
  VR(vb + 42) = 7358.25
  VR(vb + 13) = wd         ' the watchdog in force, so the PC can read it back
  GOSUB outstanding
  ndone = accepted - nout
  IF ndone > 0 THEN doneseq = TABLE(ring + (ndone MOD ringn))
  VR(vb + 22) = doneseq
  VR(vb + 23) = nout
  st = 8
  IF IDLE = FALSE THEN st = st + 1
  IF fault = 1 THEN st = st + 4
  IF fault > 1 THEN st = st + 2
  VR(vb + 25) = fault
  VR(vb + 24) = st
  VR(vb + 29) = MPOS AXIS(0)
  VR(vb + 30) = MPOS AXIS(1)
  VR(vb + 31) = MPOS AXIS(2)
  ta = MPOS AXIS(3) * PI / 180
  tb = MPOS AXIS(4) * PI / 180
  VR(vb + 32) = SIN(tb) * COS(ta)
  VR(vb + 33) = SIN(tb) * SIN(ta)
  VR(vb + 34) = -COS(tb)
  FOR j = 0 TO 4
    VR(vb + 35 + j) = AXIS_MPOS AXIS(j)
  NEXT j
  RETURN
