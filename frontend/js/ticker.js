// The scrolling ticker explaining what the robot does ("approaching exhibit 5"), §5.2.
export class TickerView {
  constructor(root) { this.root = root; this.text = null; }
  update(text) {
    if (text === this.text) return;
    this.text = text;
    this.root.textContent = text;
    this.root.classList.remove("scroll"); void this.root.offsetWidth; this.root.classList.add("scroll");
  }
}
