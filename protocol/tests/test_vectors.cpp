// The C++ codec against every shared vector (protocol/vectors/*.json, here in their generated C++
// form). GIVEN a vector, WHEN it is encoded and/or fed byte by byte to a FrameDecoder, THEN the
// bytes, the delivered frames and every counter equal the vector's expectation.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "pdms_protocol.h"

namespace {

std::string hex(const uint8_t* data, size_t size) {
  std::string out;
  char buf[4];
  for (size_t i = 0; i < size; ++i) {
    std::snprintf(buf, sizeof buf, "%02x", data[i]);
    out += buf;
  }
  return out;
}

template <typename T>
bool check_valid(const T& m, uint8_t seq, const uint8_t* frame, size_t size, std::string* why) {
  uint8_t out[pdms::kMaxFrameBytes + 8] = {};
  const size_t n = pdms::encode(m, seq, out, sizeof out);
  if (n != size || std::memcmp(out, frame, size) != 0) {
    *why = "encode gave " + hex(out, n) + ", vector has " + hex(frame, size);
    return false;
  }
  if (pdms::encode(m, seq, out, size - 1) != 0) {
    *why = "encode into a buffer one byte short did not return 0";
    return false;
  }
  pdms::FrameDecoder decoder;
  for (size_t i = 0; i < size; ++i) {
    const auto event = decoder.push(frame[i]);
    const auto expected =
        i + 1 == size ? pdms::FrameDecoder::Event::kFrame : pdms::FrameDecoder::Event::kNone;
    if (event != expected) {
      *why = "decoder event " + std::to_string(static_cast<int>(event)) + " at byte " +
             std::to_string(i);
      return false;
    }
  }
  if (decoder.msg_id() != T::kId || decoder.seq() != seq) {
    *why = "decoded id/seq differ";
    return false;
  }
  T back;
  std::memset(&back, 0x5A, sizeof back);
  if (!pdms::decode(decoder.payload(), decoder.payload_length(), &back) || back != m) {
    *why = "decoded message differs from the vector's fields";
    return false;
  }
  return decoder.counters().frames_ok == 1 && decoder.counters().bytes_skipped == 0;
}

struct ValidCase {
  const char* name;
  bool (*check)(std::string* why);
  const uint8_t* frame;
  size_t size;
};

struct InvalidCase {
  const char* name;
  const uint8_t* input;
  size_t size;
  const uint8_t* ids;
  const uint8_t* seqs;
  size_t frames;
  pdms::DecoderCounters counters;
};

#include "vectors.inc"

TEST(Vectors, EveryValidVectorEncodesAndDecodesByteForByte) {
  ASSERT_GT(sizeof kValidCases / sizeof kValidCases[0], 20u);
  for (const ValidCase& c : kValidCases) {
    std::string why;
    EXPECT_TRUE(c.check(&why)) << c.name << ": " << why;
  }
}

size_t frames_in(const uint8_t* data, size_t size) {
  pdms::FrameDecoder decoder;
  size_t frames = 0;
  for (size_t i = 0; i < size; ++i)
    frames += decoder.push(data[i]) == pdms::FrameDecoder::Event::kFrame;
  return frames;
}

TEST(Vectors, EverySingleBitFlipAndTruncationOfEveryValidFrameIsRejected) {
  // GIVEN each valid vector frame WHEN one bit before the delimiter is flipped, or the frame is cut
  // short and terminated, THEN no frame is delivered
  for (const ValidCase& c : kValidCases) {
    std::vector<uint8_t> copy(c.frame, c.frame + c.size);
    for (size_t byte = 0; byte + 1 < c.size; ++byte) {
      for (int bit = 0; bit < 8; ++bit) {
        copy[byte] = static_cast<uint8_t>(copy[byte] ^ (1u << bit));
        EXPECT_EQ(frames_in(copy.data(), copy.size()), 0u)
            << c.name << " byte " << byte << " bit " << bit;
        copy[byte] = c.frame[byte];
      }
    }
    for (size_t cut = 1; cut + 1 < c.size; ++cut) {
      std::vector<uint8_t> truncated(c.frame, c.frame + cut);
      truncated.push_back(0);
      EXPECT_EQ(frames_in(truncated.data(), truncated.size()), 0u) << c.name << " cut at " << cut;
    }
  }
}

void expect_counters(const char* name, const pdms::DecoderCounters& got,
                     const pdms::DecoderCounters& want) {
  EXPECT_EQ(got.frames_ok, want.frames_ok) << name;
  EXPECT_EQ(got.cobs_errors, want.cobs_errors) << name;
  EXPECT_EQ(got.short_frames, want.short_frames) << name;
  EXPECT_EQ(got.overruns, want.overruns) << name;
  EXPECT_EQ(got.unknown_ids, want.unknown_ids) << name;
  EXPECT_EQ(got.crc_errors, want.crc_errors) << name;
  EXPECT_EQ(got.bad_version, want.bad_version) << name;
  EXPECT_EQ(got.bad_payload, want.bad_payload) << name;
  EXPECT_EQ(got.sequence_gaps_host_to_board, want.sequence_gaps_host_to_board) << name;
  EXPECT_EQ(got.sequence_gaps_board_to_host, want.sequence_gaps_board_to_host) << name;
  EXPECT_EQ(got.bytes_skipped, want.bytes_skipped) << name;
}

TEST(Vectors, EveryInvalidVectorGivesTheExpectedFramesAndCounters) {
  ASSERT_GT(sizeof kInvalidCases / sizeof kInvalidCases[0], 20u);
  for (const InvalidCase& c : kInvalidCases) {
    pdms::FrameDecoder decoder;
    std::vector<uint8_t> ids;
    std::vector<uint8_t> seqs;
    for (size_t i = 0; i < c.size; ++i) {
      if (decoder.push(c.input[i]) == pdms::FrameDecoder::Event::kFrame) {
        ids.push_back(decoder.raw_msg_id());
        seqs.push_back(decoder.seq());
        EXPECT_EQ(
            pdms::check_payload(decoder.raw_msg_id(), decoder.payload(), decoder.payload_length()),
            pdms::PayloadStatus::kOk)
            << c.name;
      }
    }
    EXPECT_EQ(ids, std::vector<uint8_t>(c.ids, c.ids + c.frames)) << c.name;
    EXPECT_EQ(seqs, std::vector<uint8_t>(c.seqs, c.seqs + c.frames)) << c.name;
    expect_counters(c.name, decoder.counters(), c.counters);
  }
}

TEST(Vectors, AFrameOfAnotherVersionTellsWhichVersionThePeerSpeaks) {
  // GIVEN the wrong_version vector (a valid ACK frame, CRC included, with version + 1)
  const InvalidCase* wrong = nullptr;
  for (const InvalidCase& c : kInvalidCases) {
    if (std::strcmp(c.name, "wrong_version") == 0) wrong = &c;
  }
  ASSERT_NE(wrong, nullptr);
  // WHEN fed THEN the decoder reports kBadVersion once, and right then version() and the payload
  // describe the rejected frame (what a board needs to NAK a HELLO with version_mismatch)
  pdms::FrameDecoder decoder;
  size_t bad_versions = 0;
  for (size_t i = 0; i < wrong->size; ++i) {
    if (decoder.push(wrong->input[i]) != pdms::FrameDecoder::Event::kBadVersion) continue;
    ++bad_versions;
    EXPECT_EQ(decoder.version(), pdms::kProtocolVersion + 1);
    EXPECT_EQ(decoder.msg_id(), pdms::MsgId::kAck);
    EXPECT_EQ(decoder.payload_length(), sizeof(uint16_t) + sizeof(uint8_t));
  }
  EXPECT_EQ(bad_versions, 1u);
}

}  // namespace
