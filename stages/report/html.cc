#include "stages/report/html.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace giftprep::report {

std::string Escape(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&#39;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

Html& Html::Raw(Literal markup) {
  out_ += markup.view();
  return *this;
}

Html& Html::Text(std::string_view text) {
  out_ += Escape(text);
  return *this;
}

void Html::Attrs(std::initializer_list<Attr> attrs) {
  for (const Attr& a : attrs) {
    out_ += ' ';
    out_ += a.name.view();
    out_ += "=\"";
    out_ += Escape(a.value);
    out_ += '"';
  }
}

Html& Html::Open(Literal tag, std::initializer_list<Attr> attrs) {
  out_ += '<';
  out_ += tag.view();
  Attrs(attrs);
  out_ += '>';
  return *this;
}

Html& Html::Close(Literal tag) {
  out_ += "</";
  out_ += tag.view();
  out_ += '>';
  return *this;
}

Html& Html::Element(Literal tag, std::string_view text, std::initializer_list<Attr> attrs) {
  Open(tag, attrs);
  Text(text);
  return Close(tag);
}

Html& Html::Empty(Literal tag, std::initializer_list<Attr> attrs) {
  out_ += '<';
  out_ += tag.view();
  Attrs(attrs);
  out_ += "/>";
  return *this;
}

std::string Fmt(double v, int precision) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*g", precision, v);
  return buf;
}

void Histogram(Html& h, const HistogramSvg& s) {
  const double top = std::max(1.0, *std::max_element(s.counts.begin(), s.counts.end()));
  const int pad_bottom = 16, pad_top = 4;
  const double plot_h = s.height - pad_bottom - pad_top;
  const double bar_w = s.counts.empty() ? 0 : static_cast<double>(s.width) / s.counts.size();
  h.Open("figure", {{"class", "hist"}});
  h.Element("figcaption", s.title);
  h.Open("svg", {{"xmlns", "http://www.w3.org/2000/svg"},
                 {"width", std::to_string(s.width)},
                 {"height", std::to_string(s.height)},
                 {"viewBox", "0 0 " + std::to_string(s.width) + " " + std::to_string(s.height)},
                 {"role", "img"}});
  h.Element("title", s.title);
  h.Empty("line", {{"x1", "0"},
                   {"y1", Fmt(pad_top + plot_h)},
                   {"x2", std::to_string(s.width)},
                   {"y2", Fmt(pad_top + plot_h)},
                   {"class", "axis"}});
  for (size_t i = 0; i < s.counts.size(); ++i) {
    const double bh = s.counts[i] > 0 ? std::max(1.0, plot_h * s.counts[i] / top) : 0;
    h.Open("rect", {{"x", Fmt(i * bar_w + 0.5)},
                    {"y", Fmt(pad_top + plot_h - bh)},
                    {"width", Fmt(std::max(0.5, bar_w - 1))},
                    {"height", Fmt(bh)},
                    {"class", "bar"}});
    h.Element("title", i < s.labels.size() ? s.labels[i] : Fmt(s.counts[i]));
    h.Close("rect");
  }
  h.Element("text", s.left, {{"x", "0"}, {"y", std::to_string(s.height - 3)}, {"class", "tick"}});
  h.Element("text", s.right,
            {{"x", std::to_string(s.width)},
             {"y", std::to_string(s.height - 3)},
             {"class", "tick"},
             {"text-anchor", "end"}});
  h.Element(
      "text", "max " + Fmt(top, 6),
      {{"x", std::to_string(s.width)}, {"y", "12"}, {"class", "tick"}, {"text-anchor", "end"}});
  h.Close("svg");
  h.Close("figure");
}

void LinePlot(Html& h, const LinePlotSvg& s) {
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const LineSeries& l : s.series) {
    for (size_t i = 0; i < l.x.size() && i < l.y.size(); ++i) {
      if (!std::isfinite(l.y[i])) continue;
      x0 = std::min(x0, l.x[i]), x1 = std::max(x1, l.x[i]);
      y0 = std::min(y0, l.y[i]), y1 = std::max(y1, l.y[i]);
    }
  }
  h.Open("figure", {{"class", "plot"}});
  h.Element("figcaption", s.title);
  h.Open("svg", {{"xmlns", "http://www.w3.org/2000/svg"},
                 {"width", std::to_string(s.width)},
                 {"height", std::to_string(s.height)},
                 {"viewBox", "0 0 " + std::to_string(s.width) + " " + std::to_string(s.height)},
                 {"role", "img"}});
  h.Element("title", s.title);
  const double left = 44, right = 6, top = 6, bottom = 18;
  const double pw = s.width - left - right, ph = s.height - top - bottom;
  h.Empty("rect", {{"x", Fmt(left)},
                   {"y", Fmt(top)},
                   {"width", Fmt(pw)},
                   {"height", Fmt(ph)},
                   {"class", "frame"}});
  if (!std::isfinite(x0)) {
    h.Element("text", "no finite values",
              {{"x", Fmt(left + 8)}, {"y", Fmt(top + ph / 2)}, {"class", "tick"}});
  } else {
    if (x1 <= x0) x1 = x0 + 1;
    if (y1 - y0 < 1e-9) y0 -= 0.5e-3, y1 += 0.5e-3;  // a still entity: a flat line mid-plot
    auto px = [&](double x) { return left + (x - x0) / (x1 - x0) * pw; };
    auto py = [&](double y) { return top + (1 - (y - y0) / (y1 - y0)) * ph; };
    for (const LineSeries& l : s.series) {
      std::string d;
      bool pen_down = false;
      for (size_t i = 0; i < l.x.size() && i < l.y.size(); ++i) {
        if (!std::isfinite(l.y[i])) {
          pen_down = false;
          continue;
        }
        d += (pen_down ? " L" : " M") + Fmt(px(l.x[i]), 5) + " " + Fmt(py(l.y[i]), 5);
        pen_down = true;
      }
      if (d.empty()) continue;
      h.Open("path", {{"d", d},
                      {"fill", "none"},
                      {"stroke", std::string(l.colour.view())},
                      {"stroke-width", "1.5"}});
      h.Element("title", l.name);
      h.Close("path");
    }
    h.Element(
        "text", Fmt(y1, 3),
        {{"x", Fmt(left - 3)}, {"y", Fmt(top + 9)}, {"class", "tick"}, {"text-anchor", "end"}});
    h.Element(
        "text", Fmt(y0, 3),
        {{"x", Fmt(left - 3)}, {"y", Fmt(top + ph)}, {"class", "tick"}, {"text-anchor", "end"}});
    h.Element("text", Fmt(x0, 6),
              {{"x", Fmt(left)}, {"y", std::to_string(s.height - 4)}, {"class", "tick"}});
    h.Element("text", Fmt(x1, 6) + " " + s.x_label,
              {{"x", Fmt(left + pw)},
               {"y", std::to_string(s.height - 4)},
               {"class", "tick"},
               {"text-anchor", "end"}});
  }
  h.Close("svg");
  // Legend under the plot, in the series' colours.
  h.Open("div", {{"class", "legend"}});
  for (const LineSeries& l : s.series) {
    h.Element("span", l.name, {{"style", "color:" + std::string(l.colour.view())}});
  }
  h.Close("div");
  h.Close("figure");
}

}  // namespace giftprep::report
