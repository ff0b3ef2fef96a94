# pyvisa-sim definition of MTX 1054 text dialogues for tests/test_mtx1054.py.
# pyvisa-sim cannot send bytes above 0x7F, so waveforms are tested against
# tests/scpi_server.py instead; this file covers identification, configuration and the
# SYST:ERR? error queue. The commands match drivers/mtx1054_commands.toml with the options
# sensitivity=0.01 V/(m/s²), input_range=40 m/s², fs=10 kHz, record_length=10000.
spec: "1.0"
devices:
  mtx1054:
    eom:
      TCPIP SOCKET:
        q: "\n"
        r: "\n"
      ASRL INSTR:
        q: "\n"
        r: "\n"
    error:
      error_queue:
        - q: "SYST:ERR?"
          default: '0,"No error"'
          command_error: '-113,"Undefined header"'
    dialogues:
      - q: "*IDN?"
        r: "METRIX,MTX1054,000123,V1.00"
      - q: "*CLS"
      - q: "INIT:CONT OFF"
      - q: "FORM INT"
      - q: "FORM:DINT ON"
      - q: "DISP:TRAC:STAT1 ON"
      - q: "DISP:TRAC:Y:PDIV1 0.1"
      - q: "DISP:TRAC:X:PDIV 0.1"
      - q: "ACQ:POIN 10000"
  # An MTX 1054 whose firmware lacks the record-length command of the shipped table.
  mtx1054_fixed_length:
    eom:
      TCPIP SOCKET:
        q: "\n"
        r: "\n"
    error:
      error_queue:
        - q: "SYST:ERR?"
          default: '0,"No error"'
          command_error: '-113,"Undefined header"'
    dialogues:
      - q: "*IDN?"
        r: "METRIX,MTX1054,000124,V0.90"
      - q: "*CLS"
      - q: "INIT:CONT OFF"
      - q: "FORM INT"
      - q: "FORM:DINT ON"
      - q: "DISP:TRAC:STAT1 ON"
      - q: "DISP:TRAC:Y:PDIV1 0.1"
      - q: "DISP:TRAC:X:PDIV 0.1"
  # Another instrument at the address the user gave.
  multimeter:
    eom:
      TCPIP SOCKET:
        q: "\n"
        r: "\n"
    error:
      error_queue:
        - q: "SYST:ERR?"
          default: '0,"No error"'
          command_error: '-113,"Undefined header"'
    dialogues:
      - q: "*IDN?"
        r: "KEITHLEY INSTRUMENTS,MODEL 2000,1234567,A19"
resources:
  TCPIP0::127.0.0.1::5025::SOCKET:
    device: mtx1054
  ASRL1::INSTR:
    device: mtx1054
  TCPIP0::127.0.0.1::5026::SOCKET:
    device: mtx1054_fixed_length
  TCPIP0::127.0.0.1::5027::SOCKET:
    device: multimeter
