"""Test doubles for devices: a Dynamixel Protocol 2.0 bus emulator and a fake SpaceMouse HID device."""
