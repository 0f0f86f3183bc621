//! An element's client size, kept by a ResizeObserver: reading `clientWidth` in the frame after
//! the HUD wrote to the DOM forces a synchronous layout, which was most of the 3D view's and the
//! cross-section's script time. The observer reads it when the layout is already done.

export class ObservedSize {
  width: number;
  height: number;
  private readonly ro: ResizeObserver | null = null;

  constructor(el: Element, onChange?: () => void) {
    this.width = el.clientWidth;
    this.height = el.clientHeight;
    if (typeof ResizeObserver !== "undefined") {
      this.ro = new ResizeObserver(() => {
        this.width = el.clientWidth;
        this.height = el.clientHeight;
        onChange?.();
      });
      this.ro.observe(el);
    }
  }

  dispose(): void {
    this.ro?.disconnect();
  }
}
