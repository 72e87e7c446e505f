// Firmware version reported in DEVICE_INFO. The build id (git commit) comes from the build.
#pragma once

#define PDMS_FIRMWARE_MAJOR 0
#define PDMS_FIRMWARE_MINOR 1
#define PDMS_FIRMWARE_PATCH 0
#define PDMS_BOARD_NAME "pdms-mega"

#ifndef PDMS_BUILD_ID
#define PDMS_BUILD_ID 0x00000000UL
#endif
