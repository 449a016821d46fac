# Board entry of the wpimu firmware: Raspberry Pi Pico (RP2040) + MPU-6050 breakout.
# Wiring: MPU-6050 SDA -> GP4, SCL -> GP5, VCC -> 3V3, GND -> GND (AD0 low: address 0x68).
# The frames go out on the USB serial port (the host sees /dev/ttyACM0); set USE_UART to
# send them on UART0 (GP0 TX) at 460800 baud through a USB-serial adapter instead.
# Install: mpy-cross wpimu_fw.py, then copy wpimu_fw.mpy and main.py to the board
# (mpremote cp wpimu_fw.mpy main.py :). See docs/hardware.md.

import sys
import time

import wpimu_fw
from machine import I2C, UART, Pin

USE_UART = False
RATE_HZ = 200

i2c = I2C(0, sda=Pin(4), scl=Pin(5), freq=400000)
out = UART(0, baudrate=460800, tx=Pin(0), rx=Pin(1)) if USE_UART else sys.stdout.buffer
wpimu_fw.Firmware(i2c, out, time, board="pico", rate_hz=RATE_HZ).run()
