// A small HTML / SVG writer whose only way to emit data is escaped. Tag names, attribute names
// and raw markup must be string literals (checked at compile time through consteval
// constructors), so a string that came from an episode (an instruction containing `<script>`, an
// entity name, an error message) can only ever reach the page through Escape().
#pragma once

#include <cstddef>
#include <initializer_list>
#include <string>
#include <string_view>
#include <vector>

namespace giftprep::report {

// &, <, >, " and ' as character references: safe in text and in quoted attribute values.
std::string Escape(std::string_view text);

// A compile-time string: a tag or attribute name, or a piece of fixed markup.
class Literal {
 public:
  template <size_t N>
  consteval Literal(const char (&s)[N]) : s_(s, N - 1) {}  // NOLINT(google-explicit-constructor)
  std::string_view view() const { return s_; }

 private:
  std::string_view s_;
};

struct Attr {
  Literal name;
  std::string value;  // escaped when written
};

class Html {
 public:
  Html& Raw(Literal markup);
  Html& Text(std::string_view text);
  Html& Open(Literal tag, std::initializer_list<Attr> attrs = {});
  Html& Close(Literal tag);
  // <tag attrs>text</tag>
  Html& Element(Literal tag, std::string_view text, std::initializer_list<Attr> attrs = {});
  // <tag attrs/> (SVG shapes, <img>, <br>)
  Html& Empty(Literal tag, std::initializer_list<Attr> attrs = {});

  const std::string& str() const { return out_; }
  size_t size() const { return out_.size(); }

 private:
  void Attrs(std::initializer_list<Attr> attrs);
  std::string out_;
};

// Compact number formatting for labels and SVG coordinates ("0.05", "1.2e-05", "52").
std::string Fmt(double v, int precision = 4);

struct HistogramSvg {
  std::string title;                // shown above, and as the SVG's <title>
  std::vector<double> counts;       // one bar per bin
  std::vector<std::string> labels;  // one tooltip per bin (e.g. "[0.05, 0.1): 12")
  std::string left, right;          // axis labels under the first and the last bin
  int width = 220;
  int height = 90;
};
void Histogram(Html& h, const HistogramSvg& spec);

struct LineSeries {
  std::string name;
  std::vector<double> x, y;  // NaN y: a gap
  Literal colour = "#1f77b4";
};
struct LinePlotSvg {
  std::string title;
  std::vector<LineSeries> series;
  std::string x_label, y_label;
  int width = 320;
  int height = 140;
};
void LinePlot(Html& h, const LinePlotSvg& spec);

}  // namespace giftprep::report
